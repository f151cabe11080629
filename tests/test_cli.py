"""The femmelan command as a user meets it: exit codes, one-line errors, JSON output."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from femmelan.cli import main

ROOT = Path(__file__).resolve().parents[1]
TACOMA = str(ROOT / "cases" / "tacoma.toml")
SMALL = ["--set", "mesh.elements=16", "--set", "time.t_end=2", "--set", "time.dt=0.01"]


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_run_writes_output_and_summarizes(tmp_path, capsys):
    out = tmp_path / "small.h5"
    code, stdout, stderr = run_cli(capsys, "run", TACOMA, *SMALL, "-o", str(out), "--no-progress")
    assert code == 0, stderr
    assert out.exists() and out.with_suffix(".xdmf").exists()
    assert "status: completed" in stdout and "torsional stability" in stdout and "Newton:" in stdout
    # the same output again is refused without --force, nothing is touched
    mtime = out.stat().st_mtime_ns
    code, stdout, stderr = run_cli(capsys, "run", TACOMA, *SMALL, "-o", str(out))
    assert code == 2 and "--force" in stderr and len(stderr.strip().splitlines()) == 1
    assert out.stat().st_mtime_ns == mtime
    code, stdout, _ = run_cli(capsys, "run", TACOMA, *SMALL, "-o", str(out), "--force", "--json")
    summary = json.loads(stdout)
    assert summary["status"] == "completed" and summary["steps"] == 200
    assert summary["stability"]["unstable"] in (True, False)
    assert summary["output"] == str(out)


@pytest.mark.parametrize("argv,fragment", [
    (["run", "no/such/case.toml"], "does not exist"),
    (["run", TACOMA, "--set", "mesh.elemnts=3"], "did you mean 'elements'"),
    (["run", TACOMA, "--set", "initial.amplitude=-1"], "initial"),
    (["run", TACOMA, "--set", "time.dt=abc"], "time.dt"),
    (["run", TACOMA, "-o", "/no/such/dir/x.h5"], "does not exist"),
    (["modes", TACOMA, "--set", "bridge.f=900"], "bridge.f"),
    # a key with characters at which str.splitlines breaks (found by the fuzz test)
    (["run", TACOMA, "--set", "load.0\x1e0=0"], "load.0\\x1e0"),
    (["run", TACOMA, "--set", "mesh.ele\u2028ments=3"], "'ele\\u2028ments'"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, fragment):
    code, stdout, stderr = run_cli(capsys, *argv)
    assert code == 2
    assert stdout == ""
    assert len(stderr.strip().splitlines()) == 1 and fragment in stderr


def test_modes_json(capsys):
    code, stdout, _ = run_cli(capsys, "modes", TACOMA, "--set", "mesh.elements=32", "--json")
    assert code == 0
    modes = json.loads(stdout)["modes"]
    vertical = [m["sine_index"] for m in modes if m["kind"] == "vertical"]
    torsional = [m["sine_index"] for m in modes if m["kind"] == "torsional"]
    assert sorted(vertical) == list(range(1, 11)) and sorted(torsional) == [1, 2, 3, 4]
    for m in modes:
        assert m["cycles_per_minute"] == pytest.approx(60 * m["hz"])


def test_schemes_json(capsys):
    code, stdout, _ = run_cli(capsys, "schemes", "--json")
    names = [s["name"] for s in json.loads(stdout)["schemes"]]
    assert code == 0 and "newmark" in names


def test_python_dash_m_help():
    proc = subprocess.run([sys.executable, "-m", "femmelan", "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0
    for command in ("run", "modes", "plot", "info", "schemes"):
        assert command in proc.stdout


def test_info_and_plot_of_a_run(tmp_path, capsys):
    out = tmp_path / "r.h5"
    assert run_cli(capsys, "run", TACOMA, *SMALL, "-o", str(out), "--no-progress")[0] == 0
    code, stdout, _ = run_cli(capsys, "info", str(out), "--json")
    info = json.loads(stdout)
    assert code == 0 and info["status"] == "completed" and info["rows"] == 21
    assert info["t_last"] == pytest.approx(2.0) and info["nodes"] == 17
    assert info["bridge"]["H"]["unit"] == "N" and info["case"]["mesh"]["elements"] == 16
    assert info["validity"]["hangers_slack"] is True  # mode 9 at 3.87 m: 5 times the slack amplitude
    code, stdout, _ = run_cli(capsys, "info", str(out))
    assert "validity: hangers slack from t = 0 s" in stdout
    code, stdout, _ = run_cli(capsys, "plot", str(out))
    assert code == 0 and len(stdout.split()) == 4 and stdout.split()[-1].endswith("r_validity.png")
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    for command in ("info", "plot"):
        code, stdout, stderr = run_cli(capsys, command, str(bad))
        assert code == 2 and len(stderr.strip().splitlines()) == 1
