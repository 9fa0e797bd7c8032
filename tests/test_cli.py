"""The riplmi command: JSON, exit codes, one-line errors."""

import json

import pytest

REQUIRED = {"status", "reason", "F", "P", "P1", "H", "multipliers", "verification", "claim",
            "solve_time_s", "iterations"}


def test_synth_json_feasible(synth_json):
    code, d = synth_json("--system", "example-a", "--method", "di")
    assert code == 0
    assert REQUIRED <= set(d)
    assert d["status"] == "feasible" and len(d["F"]) == 4
    assert set(d["verification"]) >= {"lmi_max_eig", "P_min_eig", "P1_min_eig", "spectral_abscissa", "verified"}
    assert d["claim"] == "ultimately_bounded"
    assert d["warnings"] == []


def test_synth_paper_exits_1_with_json(synth_json):
    code, d = synth_json("--system", "rip-paper", "--method", "paper")
    assert code == 1
    assert d["status"] == "infeasible" and d["F"] is None
    # the paper's L is flagged with numbers
    assert d["warnings"] and "L is not a bound" in d["warnings"][0]
    assert d["lipschitz_check"]["sector_ratio"] > 1


def test_synth_infeasible_scale_exits_1(synth_json):
    code, d = synth_json("--system", "example-a", "--uncertainty-scale", "10")
    assert code == 1 and d["status"] == "infeasible"


def test_rip_linearized_reports_its_region(synth_json):
    code, d = synth_json("--system", "rip-linearized", "--lipschitz", "2")
    assert code == 0
    assert d["region"][0] > 0 and d["region"][2] is None  # theta is free
    assert any("bounds psi" in n for n in d["system_notes"])
    assert d["lipschitz_check"]["holds"]


def test_system_show_then_synth_from_the_file(riplmi_cli, synth_json, tmp_path):
    p = riplmi_cli("system", "show", "example-a")
    assert p.returncode == 0 and p.stdout.startswith("#")
    f = tmp_path / "a.toml"
    f.write_text(p.stdout)
    code, d = synth_json("--system", str(f), "--method", "di")
    assert code == 0 and d["status"] == "feasible"
    assert d["lipschitz_check"]["checked"] is False


@pytest.mark.parametrize(
    "args, needle",
    [
        (["synth", "--system", "nope"], "unknown system 'nope'"),
        (["synth", "--method", "lqr"], "invalid choice"),
        (["synth", "--tau", "-1"], "--tau: must be >= 0"),
        (["synth", "--tau", "nan"], "--tau: must be finite"),
        (["synth", "--lipschitz", "0"], "--lipschitz: must be > 0"),
        (["synth", "--system", "/nonexistent/x.toml"], "cannot read"),
    ],
)
def test_bad_input_exits_2_with_one_line(riplmi_cli, args, needle):
    p = riplmi_cli(*args)
    assert p.returncode == 2
    assert needle in p.stderr
    assert "Traceback" not in p.stderr
    assert p.stdout == ""


def test_malformed_toml_is_one_line(riplmi_cli, tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("tau = 1\nA = [[1.0]\n")
    p = riplmi_cli("synth", "--system", str(f))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and "line 2" in lines[0]


def test_same_inputs_same_outputs(synth_json):
    _, a = synth_json("--system", "example-a", "--method", "dd")
    _, b = synth_json("--system", "example-a", "--method", "dd")
    for d in (a, b):
        d.pop("solve_time_s")
        d.pop("solves")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_human_output(riplmi_cli):
    p = riplmi_cli("synth")
    assert p.returncode == 0
    assert "status   feasible" in p.stdout and "F =" in p.stdout
