//! Links the system OpenBLAS, which provides the BLAS and LAPACK symbols of clarabel's PSD cone.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    // pkg-config knows where Debian puts it; fall back to the plain library name
    if pkg_config::Config::new().probe("openblas").is_err() {
        println!("cargo:rustc-link-lib=openblas");
    }
}
