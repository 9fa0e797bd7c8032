"""Systems from Python: built-ins, files, matrices, and bad input as ValueError."""

import numpy as np
import pytest

import riplmi
from riplmi.design import systems


def example_a_data():
    return systems.get("example-a")


def test_builtins_and_their_shapes():
    assert systems.names() == ["example-a", "rip-paper", "rip-linearized", "rip-mujoco"]
    a = example_a_data()
    assert (a.nstates, a.ninputs, a.tau) == (3, 4, 2.0)
    assert a.A.shape == (3, 3) and a.B.shape == (3, 4) and a.C.shape == (2, 3)
    np.testing.assert_array_equal(np.diag(a.L), [0.2, 0.3, 0.4])
    # dB = 0.2 B (docs/paper.md §5); scaling multiplies D
    np.testing.assert_allclose(a.DB, 0.2 * a.B, atol=1e-12)
    np.testing.assert_allclose(systems.get("example-a", uncertainty_scale=10).DA, 10 * a.DA)
    assert a.region is None
    r = systems.get("rip-linearized", lipschitz=2.0)
    np.testing.assert_array_equal(r.L, 2.0 * np.eye(4))
    assert r.region[2] == float("inf") and r.region[0] > 0


def test_f_and_b_inverse():
    a = example_a_data()
    np.testing.assert_allclose(a.f([0, 0, 0]), [0.2, 0.3 * np.sqrt(5), 0.0])
    np.testing.assert_allclose(a.f0, a.f([0.0, 0.0, 0.0]))
    # B is 3 × 4 of full row rank: B B⁺ = I
    np.testing.assert_allclose(a.B @ a.b_inverse(), np.eye(3), atol=1e-12)
    rip = systems.get("rip-paper")
    # 4 × 1: only the Moore–Penrose inverse, B B⁺ ≠ I
    assert np.linalg.matrix_rank(rip.B @ rip.b_inverse()) == 1
    assert rip.f([0.0, 0.0, 0.0, 1e-9])[3] == pytest.approx(-0.43)
    assert rip.f([0.0, 0.0, 0.0, 0.0])[3] == 0.0  # sgn(0) = 0


def test_toml_round_trip_through_a_file(tmp_path):
    a = systems.get("example-a", uncertainty_scale=3.0)
    path = tmp_path / "a.toml"
    path.write_text(a.to_toml())
    b = systems.load(path)
    for k in ("A", "A1", "B", "C", "L", "G", "f0", "DA", "EA", "DB", "EB"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert b.f([0.0, 0.0, 0.0]) is None  # a file knows f only through L and f(0)
    assert systems.load(path, tau=0.5).tau == 0.5


def test_errors_are_value_errors_naming_the_field(tmp_path):
    assert issubclass(riplmi.RiplmiError, ValueError)
    good = dict(A=np.eye(2), A1=np.zeros((2, 2)), B=np.ones((2, 1)), C=np.eye(2), L=0.1 * np.eye(2), tau=1.0)
    systems.from_matrices(**good)
    cases = {
        "A": dict(A=np.ones((2, 3))),
        "B": dict(B=np.ones((3, 1))),
        "L": dict(L=np.ones((2, 3))),
        "A1": dict(A1=np.array([[np.nan, 0], [0, 0]])),
        "tau": dict(tau=-1.0),
        "EA": dict(DA=np.eye(2)),
    }
    for field, change in cases.items():
        with pytest.raises(ValueError, match=rf"^{field}: "):
            systems.from_matrices(**{**good, **change})
    with pytest.raises(ValueError, match=r"^system: unknown system 'nope'"):
        systems.resolve("nope")
    with pytest.raises(ValueError, match="cannot read"):
        systems.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("tau = 1.0\nA = [[1.0]\n")
    with pytest.raises(ValueError, match=r"bad.toml: .*line 2"):
        systems.load(bad)
    with pytest.raises(ValueError, match="lipschitz"):
        systems.get("rip-linearized", lipschitz=0.0)


def test_lipschitz_check_refutes_the_paper_rip_bound():
    c = systems.lipschitz_check(systems.get("rip-paper"))
    assert c["checked"] and not c["holds"]
    assert c["sector_ratio"] > 25.54 / 0.2
    ok = systems.lipschitz_check(example_a_data(), half_widths=[10.0, 10.0, 10.0])
    assert ok["holds"] and ok["sector_ratio"] <= 1.0
    r = systems.get("rip-linearized")
    assert systems.lipschitz_check(r)["holds"]
    grown = [h * 1.1 if np.isfinite(h) else 1.0 for h in r.region]
    assert not systems.lipschitz_check(r, half_widths=grown)["holds"]
