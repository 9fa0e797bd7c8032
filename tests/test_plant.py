"""The MuJoCo pendulum: compiles and runs clean, agrees with an independent integration of the
coupled equations and with their linearisation, shows backlash and friction, conserves energy."""

import math

import mujoco
import numpy as np
import pytest

from riplmi import plant, systems
from riplmi.plant import PARAMS, RipVariant

IA = 1e-5  # the rod's axial inertia in rip.xml


def _steps(model, seconds):
    return int(round(seconds / model.opt.timestep))


def _coupled_rhs(v: RipVariant):
    """The rotary-pendulum equations from the parameters (Lagrange, α = 0 upright, (9)'s signs):
    M(α) q̈ + c(q, q̇) = τ, M = [[A_p − I_a + B_p sin²α + I_a cos²α, C_p cos α], [·, B_p]]."""
    P = PARAMS
    J = P["A_p"] - IA  # rip.xml puts M_θθ = A_p exactly at upright, the rod's axial inertia included

    def rhs(t, x):
        a, ad, th, thd = x
        Mtt = J + P["B_p"] * math.sin(a) ** 2 + IA * math.cos(a) ** 2
        Mta = P["C_p"] * math.cos(a)
        tau_t = (-v.arm_damping * thd - v.arm_stiffness * th - (P["B_p"] - IA) * math.sin(2 * a) * ad * thd
                 + P["C_p"] * math.sin(a) * ad**2)
        tau_a = (P["B_p"] - IA) * math.sin(a) * math.cos(a) * thd**2 + P["D_p"] * math.sin(a) - v.pendulum_damping * ad
        acc = np.linalg.solve([[Mtt, Mta], [Mta, P["B_p"]]], [tau_t, tau_a])
        return [ad, acc[1], thd, acc[0]]

    return rhs


@pytest.mark.parametrize("scene", ["rip.xml", "scene.xml"])
@pytest.mark.parametrize("variant", [{}, RipVariant.ideal().__dict__, {"play": 0.02, "coulomb": 3.0}])
def test_scenes_run_under_random_control_without_warnings(scene, variant):
    model, data = plant.load_rip(plant.mjcf_path(scene), **variant)
    rng = np.random.default_rng(1)
    for _ in range(_steps(model, 1.0)):
        data.ctrl[:] = rng.uniform(-model.actuator_ctrlrange[0, 1], model.actuator_ctrlrange[0, 1])
        mujoco.mj_step(model, data)
    assert all(w.number == 0 for w in data.warning)
    assert np.all(np.isfinite(data.qpos))


def test_physical_parameters_reproduce_the_printed_constants():
    P = PARAMS
    m, l, r, g = P["m_p"], P["l_p"], P["r_a"], P["g"]
    assert m * l**2 / 3 == pytest.approx(0.237) and m * r * l / 2 == pytest.approx(0.237)
    assert m * g * l / 2 == pytest.approx(6.052) and m * r**2 + P["J_b"] == pytest.approx(3.291)
    model, data = plant.load_rip(**RipVariant.ideal().__dict__)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    # (θ, α) block at upright: [[A_p, C_p], [C_p, B_p]], A_p exactly (the armature takes the rest of J_b)
    # (the XML's 8-digit mass and lengths: B_p and C_p to 1e-8)
    assert abs(M[0, 0] - 3.291) < 1e-10
    np.testing.assert_allclose(M, [[3.291, 0.237], [0.237, 0.237]], rtol=0, atol=1e-8)


def test_free_response_matches_the_coupled_equations():
    # MuJoCo RK4 at dt = 1e-3 against DOP853 at 1e-12 on the same equations, over 2 s from a tilt
    # of 0.2 rad (the pendulum falls through); RK4's global error O(dt⁴), amplified by the
    # instability (rate ≈ 5/s), stays below 1e-5
    from scipy.integrate import solve_ivp

    v = RipVariant.ideal()
    model, data = plant.load_rip(**v.__dict__)
    x0 = np.array([0.2, 0.0, 0.0, 0.0])
    plant.set_state(model, data, x0)
    n = _steps(model, 2.0)
    xs = [plant.state(model, data)]
    for _ in range(n):
        mujoco.mj_step(model, data)
        xs.append(plant.state(model, data))
    t = np.arange(n + 1) * model.opt.timestep
    ref = solve_ivp(_coupled_rhs(v), (0, t[-1]), x0, method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    err = np.abs(ref.sol(t).T - np.array(xs)).max()
    assert np.abs(np.array(xs)[:, 0]).max() > 3.0, "the pendulum falls through"
    assert err < 1e-5, err


def test_linearisation_matches_the_analytic_one_and_differs_from_12():
    model, data = plant.load_rip(**RipVariant.ideal().__dict__)
    A, B = plant.linearize(model, data)
    Aa, Ba = plant.analytic_linearization()
    # implicitfast over dt_lin = 1e-6: O(dt_lin |A|²) ≈ 1e-3 at most; found 1.4e-5
    np.testing.assert_allclose(A, Aa, atol=1e-4)
    np.testing.assert_allclose(B, Ba, atol=1e-4)
    c = plant.compare_with_paper()
    Ap, Bp = plant.paper_model()
    assert A[1, 0] == pytest.approx(PARAMS["D_p"] * PARAMS["A_p"] / (PARAMS["A_p"] * PARAMS["B_p"] - PARAMS["C_p"] ** 2), rel=1e-4)
    assert abs(A[1, 0] - Ap[1, 0]) > 1.0 and abs(A[3, 0]) > 1.0 and Ap[3, 0] == 0
    assert abs(B[0, 0]) < 1e-4 and Bp[0, 0] == 0.2
    assert c["controllability_rank"]["mujoco"] == 4
    assert c["controllability_rank"]["paper_12_physical_B"] < 4
    with pytest.raises(ValueError, match="play"):
        plant.linearize(*plant.load_rip())


def test_backlash_lets_the_arm_lag_by_up_to_the_play():
    play = 0.01
    model, data = plant.load_rip(play=play, coulomb=0.0, arm_stiffness=0.0)
    plant.set_state(model, data, [math.pi, 0, 0, 0])  # hanging: a stable pendulum
    _, p, _ = plant._dofs(model)
    lag = []
    for k in range(_steps(model, 4.0)):
        data.ctrl[0] = 5.0 * math.sin(2 * math.pi * 1.0 * k * model.opt.timestep)
        mujoco.mj_step(model, data)
        lag.append(data.qpos[p])
    lag = np.abs(lag)
    # the gap is used (the arm lags) and the limit holds up to its soft-constraint penetration
    assert lag.max() > 0.8 * play
    assert lag.max() < 1.1 * play
    rigid, rd = plant.load_rip(play=0.0)
    assert rigid.nv == 2 and plant._dofs(rigid)[1] is None  # play 0 removes the hinge exactly


def test_coulomb_friction_stops_a_coasting_arm_and_holds_a_small_torque():
    def coast(coulomb):
        model, data = plant.load_rip(coulomb=coulomb, arm_damping=0.0, arm_stiffness=0.0, play=0.0, pendulum_damping=0.5)
        plant.set_state(model, data, [math.pi, 0, 0, 1.0])
        for _ in range(_steps(model, 4.0)):
            mujoco.mj_step(model, data)
        return plant.state(model, data)[3]

    # J θ̈ = −G_p: it stops after about A_p θ̇0 / G_p ≈ 2.3 s; without friction it coasts on
    assert abs(coast(PARAMS["G_p"])) < 1e-2
    assert abs(coast(0.0)) > 0.9

    def push(torque):
        model, data = plant.load_rip(play=0.0, arm_stiffness=0.0)
        plant.set_state(model, data, [math.pi, 0, 0, 0])
        data.ctrl[0] = torque / model.actuator_gear[0, 0]
        for _ in range(_steps(model, 2.0)):
            mujoco.mj_step(model, data)
        return abs(plant.state(model, data)[2])

    assert push(0.5 * PARAMS["G_p"]) < 1e-3  # below G_p: held (frictionloss creeps only slightly)
    assert push(2.0 * PARAMS["G_p"]) > 0.05


def test_energy_is_conserved_without_dissipation():
    model, data = plant.load_rip(**RipVariant.ideal(arm_damping=0.0, pendulum_damping=0.0).__dict__)
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    plant.set_state(model, data, [0.5, 0.0, 0.1, 0.5])
    e0 = data.energy.sum()
    drift = 0.0
    for _ in range(_steps(model, 5.0)):
        mujoco.mj_step(model, data)
        drift = max(drift, abs(data.energy.sum() - e0))
    # RK4 at dt = 1e-3: relative energy error O(dt⁴) per unit time; found 2e-8 over 5 s
    assert drift / abs(e0) < 1e-6


def test_encoders_quantise_and_difference():
    counts = 1024
    model, data = plant.load_rip(encoder_counts_pendulum=counts, encoder_counts_arm=counts, play=0.02, arm_encoder="motor")
    q = 2 * math.pi / counts
    assert plant.Encoders.quantize(0.26 * q, counts) == 0.0
    assert plant.Encoders.quantize(0.74 * q, counts) == q
    enc = plant.Encoders(model, dt_control=model.opt.timestep)
    plant.set_state(model, data, [0.1, 0.0, 0.0, 0.0])
    m_, p, a = plant._dofs(model)
    data.qpos[p] = 0.015  # the arm ahead of the motor by 0.015 within the play
    y0 = enc.measure(data)
    assert abs(y0[0] - 0.1) <= q / 2 and y0[0] / q == pytest.approx(round(y0[0] / q))
    assert abs(y0[2]) <= q / 2  # the motor-side encoder does not see the play
    arm_model, arm_data = plant.load_rip(encoder_counts_arm=counts, play=0.02, arm_encoder="arm")
    arm_data.qpos[plant._dofs(arm_model)[1]] = 0.015
    assert abs(plant.Encoders(arm_model, dt_control=0.001).measure(arm_data)[2] - 0.015) <= q / 2
    # velocities are finite differences of the quantised angles
    data.qpos[a] += 10 * q
    y1 = enc.measure(data)
    assert y1[1] == pytest.approx(10 * q / model.opt.timestep, rel=1e-9, abs=q / model.opt.timestep)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"play": -0.1}, "play"), ({"pendulum_mass_scale": 0.0}, "pendulum_mass_scale"),
     ({"encoder_counts_arm": -5}, "encoder_counts_arm"), ({"timestep": float("nan")}, "timestep"),
     ({"arm_encoder": "gear"}, "arm_encoder"), ({"nope": 1}, "nope")],
)
def test_bad_variants_name_the_parameter(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}: "):
        plant.load_rip(**kwargs)


def test_missing_and_malformed_mjcf(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        plant.load_rip(str(tmp_path / "none.xml"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body>")
    with pytest.raises(ValueError, match="XML parse error"):  # MuJoCo's own message, passed on
        plant.load_rip(str(bad))


def test_plant_cli(riplmi_cli):
    p = riplmi_cli("plant", "check", "--variant", "play=-1")
    assert p.returncode == 2 and p.stderr.strip().endswith("play: must be >= 0, got -1.0")
    assert riplmi_cli("plant", "check").returncode == 0
    p = riplmi_cli("plant", "linearize")
    assert p.returncode == 0 and "controllability rank 2 < 4" in p.stdout


def test_rip_mujoco_system_synthesises(synth_json):
    s = systems.get("rip-mujoco")
    assert s.name == "rip-mujoco" and s.nstates == 4 and s.region[0] > 0
    chk = systems.lipschitz_check(s)
    assert chk["holds"]
    grown = [r * 1.1 if math.isfinite(r) else 1.0 for r in s.region]
    assert not systems.lipschitz_check(s, half_widths=grown)["holds"]
    code, d = synth_json("--system", "rip-mujoco", "--method", "di")
    assert code == 0 and d["status"] == "feasible" and d["claim"] == "ultimately_bounded"


def test_dcmotor_variant_has_the_stall_torque_and_a_back_emf():
    import mujoco

    v = RipVariant.ideal(actuator="dcmotor")
    model, data = plant.load_rip(**v.__dict__)
    u = 2.0
    for omega in (0.0, 1.5):
        plant.set_state(model, data, [math.pi, 0.0, 0.0, omega])
        data.ctrl[0] = u
        mujoco.mj_forward(model, data)
        N = PARAMS["I_p"] * v.motor_resistance / v.motor_constant
        want = N * v.motor_constant * (u - N * v.motor_constant * omega) / v.motor_resistance
        # the torque on the motor hinge (actuator_force is before the gear)
        torque = data.qfrc_actuator[plant._dofs(model)[0]]
        assert torque == pytest.approx(want, rel=1e-9), omega
        assert torque == pytest.approx(N * data.actuator_force[0], rel=1e-12)
    assert torque < PARAMS["I_p"] * u  # the back-EMF opposes the motion
    with pytest.raises(ValueError, match="^actuator: "):
        plant.load_rip(actuator="stepper")
