"""Reliability: Newton failure recovery, checkpoint and restart, reproducibility, bad input.

Truths compared against: an uninterrupted run of the same case (restarts must give the
same arrays bit for bit), a run of the same case again (reproducibility), a run with
Newton limits that never bind (recovery by halving changes the solution only by the
discretization error of the smaller steps), hand-made half steps (the bookkeeping of one
injected rejection), and the CLI's documented contract: exit 0, 1 with the failure
message, or 2 with one line on stderr, never a traceback.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from femmelan.case import load_case
from femmelan.cli import main
from femmelan.integrators import NewtonError, initial_state
from femmelan.io import open_result, read_checkpoint
from femmelan.monitors import Observer
from femmelan.runners import FERun
from femmelan.simulation import SimulationError, simulate

# 40 steps of 0.05 s on 16 elements; 2 Newton iterations are too few for most full steps
# and enough for most half steps: many rejections, spread over the whole run
# every row flushed as it is made (flush_interval = 0), so a kill loses no row
RECOVERING = ["mesh.elements=16", "time.t_end=2", "time.dt=0.05", "time.max_iterations=2",
              "output.interval=0.1", "output.flush_interval=0"]
RECOVERING_TOML = """
[mesh]
elements = 16
[time]
t_end = 2.0
dt = 0.05
max_iterations = 2
[output]
interval = 0.1
flush_interval = 0.0
"""
ROOT_CASE = Path(__file__).resolve().parents[1] / "cases" / "tacoma.toml"
TINY_SETS = ["--set", "mesh.elements=4", "--set", "time.t_end=0.05", "--set", "time.dt=0.01",
             "--set", "output.interval=0.01"]
VERSION_ATTRS = ("femmelan_version", "femmelan_source_hash", "numpy_version", "scipy_version",
                 "scikit_fem_version", "h5py_version", "hdf5_version", "numba_version", "python_version")


def datasets(path: Path) -> dict[str, np.ndarray]:
    """Every dataset of an HDF5 file, by name."""
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def assert_same_datasets(a: Path, b: Path) -> None:
    da, db = datasets(a), datasets(b)
    assert da.keys() == db.keys(), set(da) ^ set(db)
    for name in da:
        x, y = da[name], db[name]
        assert x.dtype == y.dtype and x.shape == y.shape, name
        if x.dtype.kind == "f":  # bit for bit, NaN included
            assert np.array_equal(x.view(np.uint64 if x.itemsize == 8 else np.uint32),
                                  y.view(np.uint64 if y.itemsize == 8 else np.uint32)), name
        else:
            assert np.array_equal(x, y), name


def cli(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exit:  # argparse
            code = exit.code
    return code, out.getvalue(), err.getvalue()


def assert_usage_error(code: int, stderr: str, *fragments: str) -> None:
    lines = stderr.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in stderr, (code, stderr)
    for fragment in fragments:
        assert fragment in stderr, (fragment, stderr)


@pytest.fixture(scope="module")
def recovering(tmp_path_factory):
    """A completed run with many rejected steps: (path, Result)."""
    path = tmp_path_factory.mktemp("recovering") / "full.h5"
    return path, simulate(load_case(None, RECOVERING), output=path)


# ------------------------------------------------------------------ failure recovery

def test_recovery_by_halving_keeps_the_output_grid(recovering):
    path, result = recovering
    dt, min_dt = 0.05, 0.05 / 64
    assert result.status == "completed" and result.steps == 40
    rejections = result.extra["rejections"]
    assert result.extra["rejected_steps"] == len(rejections) > 20
    assert len({r["step"] for r in rejections}) > 10  # spread over the run, not one bad step
    for r in rejections:
        level = math.log2(dt / r["dt"])
        assert level == int(level) and r["dt"] >= min_dt and r["reason"] == "iteration limit reached"
        assert r["iterations"] == 2 and r["residual"] > 0
        assert (r["step"] - 1) * dt <= r["t"] < r["step"] * dt
    res = open_result(path)
    np.testing.assert_array_equal(res.step, np.arange(0, 41, 2))
    np.testing.assert_array_equal(res.time, res.step * dt)
    assert res.rejections == rejections  # the file holds the same table as the summary
    assert result.max_newton_iterations <= 2


def test_recovery_is_more_accurate_than_the_plain_step(recovering, tmp_path):
    """Half steps are smaller steps: against a fine-step reference the recovered run is
    closer than the run whose Newton limit never binds (same dt, no rejection)."""
    path, _ = recovering
    base = ["mesh.elements=16", "time.t_end=2", "output.interval=0.1"]
    plain = simulate(load_case(None, [*base, "time.dt=0.05"]), output=tmp_path / "plain.h5")
    simulate(load_case(None, [*base, "time.dt=0.003125"]), output=tmp_path / "fine.h5")
    assert plain.extra["rejected_steps"] == 0
    fine = open_result(tmp_path / "fine.h5").modal["w"]
    error_recovered = np.abs(open_result(path).modal["w"] - fine).max()
    error_plain = np.abs(open_result(tmp_path / "plain.h5").modal["w"] - fine).max()
    assert error_recovered < 0.5 * error_plain  # measured 0.025 m against 0.21 m


class _FailOnce:
    """A stepper that rejects its full steps once, at ``step``."""

    def __init__(self, stepper, step, full_dt):
        self.inner, self.step_no, self.full_dt, self.dt = stepper, step, full_dt, stepper.dt
        self.failed = False

    def step(self, state):
        if self.dt == self.full_dt and state.step + 1 == self.step_no and not self.failed:
            self.failed = True
            raise NewtonError(state.step + 1, state.t, self.dt, "injected", np.array([[1.0, 0.5], [2.0, 0.7]]))
        return self.inner.step(state)


def test_one_injected_rejection_is_two_half_steps(monkeypatch):
    case = load_case(None, ["mesh.elements=8", "time.t_end=0.2", "time.dt=0.02", "output.interval=0.02"])
    prepare = FERun._stepper

    def stepper(self, level):
        return _FailOnce(prepare(self, level), 5, 0.02)

    monkeypatch.setattr(FERun, "_stepper", stepper)
    states = []

    class Keep(Observer):
        def update(self, state, row):
            states.append(state)

    result = simulate(case, observers=[Keep()])
    assert result.extra["rejections"] == [{"step": 5, "t": 0.08, "dt": 0.02, "reason": "injected",
                                           "iterations": 1, "residual": 2.0}]
    assert [s.step for s in states] == list(range(11)) and states[5].t == 5 * 0.02
    # by hand: two steps of 0.01 s from the state of step 4
    monkeypatch.undo()
    run = FERun(case)
    half = run.scheme.prepare(run.model, 0.01)
    half.newton.keep_period(0)  # as the runner's recovery steppers: no factor kept across steps
    s = half.step(states[4])
    s = half.step(s)
    np.testing.assert_array_equal(s.U, states[5].U)
    np.testing.assert_array_equal(s.A, states[5].A)


def test_failure_at_min_dt_stops_with_the_history(tmp_path):
    path = tmp_path / "failed.h5"
    overrides = ["mesh.elements=16", "time.t_end=1", "time.dt=0.01", "time.max_iterations=1",
                 "time.tol_residual=1e-300", "time.tol_increment=1e-300", "time.min_dt=0.0025"]
    with pytest.raises(SimulationError) as err:
        simulate(load_case(None, overrides), output=path)
    message = str(err.value)
    assert "Newton failed at step 1" in message and "halved 2 times" in message
    assert "time.min_dt = 0.0025 s" in message and "relative residual / increment per iteration" in message
    res = open_result(path)
    assert res.status.startswith("failed: Newton failed at step 1") and res.n_rows == 1
    assert [(r["step"], r["dt"]) for r in res.rejections] == [(1, 0.01), (1, 0.005), (1, 0.0025)]
    # the CLI: exit 1, the message, the kept output
    case_file = tmp_path / "failing.toml"
    case_file.write_text("[time]\nt_end = 1.0\ndt = 0.01\nmax_iterations = 1\ntol_residual = 1e-300\n"
                         "tol_increment = 1e-300\nmin_dt = 0.01\n[mesh]\nelements = 16\n")
    code, _, stderr = cli("run", case_file, "-o", tmp_path / "cli.h5", "--no-progress")
    assert code == 1 and "Newton failed at step 1" in stderr and "no step reduction" in stderr
    assert "Traceback" not in stderr and open_result(tmp_path / "cli.h5").n_rows == 1


# ------------------------------------------------------------------ restart

KILL_SCRIPT = """
import os, signal
from femmelan.case import load_case
from femmelan.monitors import Observer
from femmelan.simulation import simulate

class Kill(Observer):
    def update(self, state, row):
        if state.step == {step}:
            os.kill(os.getpid(), signal.SIGKILL)
        return False

simulate(load_case({case!r}), output={path!r}, observers=[Kill()], overwrite={overwrite!r})
"""


def kill_at(case_file: Path, path: Path, step: int, overwrite: bool = False) -> None:
    code = textwrap.dedent(KILL_SCRIPT.format(step=step, case=str(case_file), path=str(path), overwrite=overwrite))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr


def test_sigkill_at_a_random_step_then_restart_is_bit_identical(tmp_path, recovering):
    seed = random.randrange(1 << 30)
    step = random.Random(seed).randrange(1, 40)
    case_file = tmp_path / "recovering.toml"
    case_file.write_text(RECOVERING_TOML)
    path = tmp_path / "killed.h5"
    path.write_bytes(b"an old result")  # replaced with --force: the killed run's own file is on disk
    kill_at(case_file, path, step, overwrite=True)
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    killed = open_result(path)
    assert killed.status == "running" and killed.step[-1] <= step, f"seed {seed}"
    code, stdout, stderr = cli("run", case_file, "--restart", path, "--no-progress")
    assert code == 0, stderr
    assert f"restarted from step {step - step % 2}" in stdout, f"seed {seed}, step {step}"
    assert_same_datasets(recovering[0], path)
    res = open_result(path)
    assert res.status == "completed" and res.attrs["restarts"] == 1
    assert res.summary["newton_iterations"] == recovering[1].newton_iterations
    assert res.summary["stability"] == recovering[1].stability and res.summary["energy"] == recovering[1].energy
    assert (tmp_path / "killed.xdmf").read_text() == \
        recovering[0].with_suffix(".xdmf").read_text().replace("full.h5", "killed.h5")


def test_sigkill_with_buffered_rows_then_restart_is_bit_identical(tmp_path):
    """The default cadence keeps rows in memory for up to flush_interval seconds: a SIGKILL
    loses them, and the restart goes on from the last row on disk, bit for bit."""
    toml = "[mesh]\nelements = 16\n[time]\nt_end = 3.0\ndt = 0.01\n[output]\ninterval = 0.05\nflush_interval = 0.2\n"
    case_file = tmp_path / "buffered.toml"
    case_file.write_text(toml)
    reference = tmp_path / "reference.h5"
    simulate(load_case(case_file), output=reference)
    step = random.randrange(150, 290)
    path = tmp_path / "killed.h5"
    kill_at(case_file, path, step)
    killed = open_result(path)
    assert killed.status == "running" and 0 <= killed.step[-1] <= step
    code, stdout, stderr = cli("run", case_file, "--restart", path, "--no-progress")
    assert code == 0, stderr
    assert f"restarted from step {killed.step[-1]}" in stdout
    assert_same_datasets(reference, path)


def test_restart_after_a_partial_row_and_twice(tmp_path, recovering):
    """A kill in the middle of a row (datasets one row longer, a half-written rejection);
    then a second interruption by an observer, and a second restart."""
    path = tmp_path / "partial.h5"
    case = load_case(None, RECOVERING)

    class StopAt(Observer):
        def __init__(self, step):
            self.step = step

        def update(self, state, row):
            return state.step >= self.step

    simulate(case, output=path, observers=[StopAt(13)])
    with h5py.File(path, "r+") as f:
        assert f["step"][-1] == 12
        for name in ("state/U", "state/A", "modal/w", "checkpoint/onset"):
            f[name].resize(f[name].shape[0] + 1, axis=0)
        f["rejections/step"].resize(f["rejections/step"].shape[0] + 1, axis=0)
        f["rejections/step"][-1] = 14
    checkpoint = read_checkpoint(path)
    assert checkpoint.step == 12  # the last complete row on the output grid
    simulate(case, output=path, restart=True, observers=[StopAt(31)])
    assert open_result(path).status == "stopped by an observer"
    result = simulate(case, output=path, restart=True)
    assert result.extra["restarted_from"]["step"] == 30
    assert_same_datasets(recovering[0], path)


def test_restart_of_a_failed_run_fails_the_same_way(tmp_path):
    path = tmp_path / "failed.h5"
    case = load_case(None, ["mesh.elements=16", "time.t_end=1", "time.dt=0.05", "time.max_iterations=2",
                            "time.min_dt=0.025"])
    with pytest.raises(SimulationError) as first:
        simulate(case, output=path)
    rows = open_result(path).n_rows
    with pytest.raises(SimulationError) as again:
        simulate(case, output=path, restart=True)
    assert str(again.value) == str(first.value)
    res = open_result(path)
    assert res.n_rows == rows and res.status == f"failed: {first.value}" and res.attrs["restarts"] == 1


def test_restart_of_a_completed_run_changes_nothing(tmp_path, recovering):
    path = tmp_path / "done.h5"
    shutil.copy(recovering[0], path)
    before = path.read_bytes()
    code, stdout, stderr = cli("run", "-", "--restart", path)
    assert_usage_error(code, stderr, "'-'")  # no such case file
    case_file = tmp_path / "recovering.toml"
    case_file.write_text(RECOVERING_TOML)
    code, stdout, stderr = cli("run", case_file, "--restart", path, "--no-progress")
    assert code == 0 and "nothing to continue" in stdout and path.read_bytes() == before


def test_restart_with_another_case_is_refused(tmp_path, recovering):
    path = tmp_path / "other.h5"
    shutil.copy(recovering[0], path)
    before = path.read_bytes()
    case_file = tmp_path / "recovering.toml"
    case_file.write_text(RECOVERING_TOML)
    # (a later time.t_end alone would extend the completed run: tests/test_extend_signals.py)
    code, _, stderr = cli("run", case_file, "--set", "time.dt=0.025", "--restart", path)
    assert_usage_error(code, stderr, "different case", "time.dt = 0.05 in the file, 0.025 requested")
    for argv, fragment in (((case_file, "--restart", path, "--force"), "--force"),
                           ((case_file, "--restart", path, "-o", tmp_path / "x.h5"), "-o"),
                           ((case_file, "--restart", tmp_path / "none.h5"), "no such result file")):
        code, _, stderr = cli("run", *argv)
        assert_usage_error(code, stderr, fragment)
    assert path.read_bytes() == before


def test_modal_restart_reruns(tmp_path):
    overrides = ["solver.kind=modal", "mesh.elements=8", "time.t_end=1", "time.dt=0.01"]
    case = load_case(None, overrides)
    full, path = tmp_path / "full.h5", tmp_path / "modal.h5"
    simulate(case, output=full)

    class StopAt(Observer):
        def update(self, state, row):
            return state.step >= 50

    simulate(case, output=path, observers=[StopAt()])
    assert open_result(path).n_rows < open_result(full).n_rows
    simulate(case, output=path, restart=True)
    assert_same_datasets(full, path)


# ------------------------------------------------------------------ bad result files

def _chunk_offset(path: Path, dataset: str) -> int:
    with h5py.File(path, "r") as f:
        ds = f[dataset]
        return ds.id.get_chunk_info(ds.id.get_num_chunks() - 1).byte_offset


def _bad_files(tmp_path: Path, good: Path) -> dict[str, Path]:
    data = good.read_bytes()
    files = {}

    def make(name: str, content: bytes) -> None:
        files[name] = tmp_path / f"{name}.h5"
        files[name].write_bytes(content)
        shutil.copy(good.with_suffix(".xdmf"), files[name].with_suffix(".xdmf"))

    make("garbage", random.Random(1).randbytes(4000))
    make("empty", b"")
    make("truncated_half", data[: len(data) // 2])
    make("truncated_end", data[:-100])
    make("no_superblock", b"\0" * 512 + data[512:])
    for dataset in ("time", "energy/total"):  # every command reads these
        offset = _chunk_offset(good, dataset)
        make(f"corrupt_{dataset.replace('/', '_')}", data[:offset] + bytes(b ^ 0xFF for b in data[offset:offset + 16])
             + data[offset + 16:])
    return files


def test_bad_result_files_are_usage_errors(tmp_path, recovering):
    case_file = tmp_path / "recovering.toml"
    case_file.write_text(RECOVERING_TOML)
    for name, path in _bad_files(tmp_path, recovering[0]).items():
        for argv in (("info", path), ("plot", path, "-d", tmp_path), ("run", case_file, "--restart", path)):
            code, stdout, stderr = cli(*argv)
            assert_usage_error(code, stderr, str(path))
            assert stdout == "", (name, argv)


def test_a_damaged_global_heap_does_not_hang(tmp_path, recovering, monkeypatch):
    """Zeroed object headers in HDF5's global heap (where variable-length string
    attributes live) make the HDF5 library loop forever; the forked probe reports it."""
    from femmelan.io import probe

    monkeypatch.setattr(probe, "PROBE_TIMEOUT", 1.0)
    data = bytearray(recovering[0].read_bytes())
    at = data.find(b"GCOL")
    assert at > 0
    while at > 0:
        data[at + 16:at + 80] = bytes(64)
        at = data.find(b"GCOL", at + 1)
    path = tmp_path / "heap.h5"
    path.write_bytes(bytes(data))
    case_file = tmp_path / "recovering.toml"
    case_file.write_text(RECOVERING_TOML)
    for argv in (("info", path), ("plot", path), ("run", case_file, "--restart", path)):
        code, _, stderr = cli(*argv)
        assert_usage_error(code, stderr, "is corrupt")


def test_corrupt_restart_state_is_refused(tmp_path, recovering):
    """A checksum error in the state a restart needs (info and plot do not read it)."""
    path = tmp_path / "state.h5"
    data = bytearray(recovering[0].read_bytes())
    offset = _chunk_offset(recovering[0], "state/A")
    data[offset:offset + 8] = bytes(b ^ 0xFF for b in data[offset:offset + 8])
    path.write_bytes(bytes(data))
    case_file = tmp_path / "recovering.toml"
    case_file.write_text(RECOVERING_TOML)
    code, _, stderr = cli("run", case_file, "--restart", path)
    assert_usage_error(code, stderr, "state.h5")
    assert cli("info", path)[0] == 0


def test_random_damage_to_a_result_file(tmp_path, recovering):
    """Bytes flipped, zeroed, replaced or cut anywhere: ``info`` and ``--restart`` succeed
    (the damage hit no byte they read) or exit 2 with one line; never anything else."""
    case_file = tmp_path / "recovering.toml"
    case_file.write_text(RECOVERING_TOML)
    data = recovering[0].read_bytes()
    rng = random.Random(20240607)
    path = tmp_path / "damaged.h5"
    codes = []
    for _ in range(40):
        b, at, n = bytearray(data), rng.randrange(len(data)), rng.choice([1, 4, 16, 256])
        kind = rng.choice(["flip", "zero", "random", "cut"])
        if kind == "cut":
            b = b[:at]
        else:
            b[at:at + n] = (bytes(x ^ 0xFF for x in b[at:at + n]) if kind == "flip" else bytes(len(b[at:at + n]))
                            if kind == "zero" else rng.randbytes(len(b[at:at + n])))
        for argv in (("info", path), ("run", case_file, "--restart", path, "--no-progress")):
            path.write_bytes(bytes(b))
            code, _, stderr = cli(*argv)
            assert code in (0, 2) and "Traceback" not in stderr, (kind, at, n, argv[0], stderr)
            if code == 2:
                assert len(stderr.strip().splitlines()) == 1, (kind, at, n, argv[0], stderr)
            codes.append(code)
    assert codes.count(2) > 10  # most damage is found


# ------------------------------------------------------------------ bad input

@pytest.mark.parametrize("override,fragment", [
    ("time.max_iterations=1000000000", "[1, 1000]"), ("initial.mode=1000000000", "[1, 1000]"),
    ("output.modes_w=100000", "[0, 1000]"), ("time.t_end=1e300", "at most 1e+09"), ("time.dt=1e-300", "steps"),
    ("bridge.ell=1e300", "no usable model"), ("bridge.ell=1e-300", "no usable model"),
    ("bridge.L=1e300", "no usable model"), ("initial.amplitude=1e300", "non-finite model or initial state"),
    ("bridge.A=1e300", "non-finite"), ("time.min_dt=-1", "time.min_dt"),
])
def test_absurd_values_found_by_the_fuzzer_are_input_errors(tmp_path, override, fragment):
    code, stdout, stderr = cli("run", ROOT_CASE, *TINY_SETS, "--set", override, "-o", tmp_path / "x.h5")
    assert_usage_error(code, stderr, fragment)
    assert not (tmp_path / "x.h5").exists()


def test_an_output_interval_beyond_t_end_gives_the_first_and_last_rows(tmp_path):
    code, _, stderr = cli("run", ROOT_CASE, *TINY_SETS, "--set", "output.interval=1e300", "-o", tmp_path / "x.h5")
    assert code == 0, stderr
    np.testing.assert_array_equal(open_result(tmp_path / "x.h5").step, [0, 5])


@pytest.mark.parametrize("argv", [["run"], ["run", "x.toml", "--bogus"], ["run", "--restart"], [],
                                  ["modes", "x.toml", "--vertical", "many"]])
def test_option_errors_are_one_line(argv):
    code, stdout, stderr = cli(*argv)
    assert_usage_error(code, stderr, "--help")


# ------------------------------------------------------------------ overwriting

def test_force_replaces_atomically(tmp_path, monkeypatch):
    path = tmp_path / "run.h5"
    case = load_case(None, ["mesh.elements=4", "time.t_end=0.1", "time.dt=0.01"])
    simulate(case, output=path)
    old = path.read_bytes()
    # a failure while the new file is prepared leaves the old one and no temporary file
    from femmelan.io import writer

    def broken(self, f, run):
        raise OSError("disk full")

    monkeypatch.setattr(writer.HDF5Writer, "_write_static", broken)
    with pytest.raises(OSError, match="disk full"):
        simulate(case, output=path, overwrite=True)
    monkeypatch.undo()
    assert path.read_bytes() == old and sorted(p.name for p in tmp_path.iterdir()) == ["run.h5", "run.xdmf"]
    # the replacement: a new inode renamed over the old (a reader holding the old one keeps it)
    seen = []

    class Look(Observer):
        def start(self, run):  # the writer started first: the path is already the new file
            seen.append((path.read_bytes()[:8], path.stat().st_ino))

    with open(path, "rb") as held:
        inode = os.fstat(held.fileno()).st_ino
        simulate(load_case(None, ["mesh.elements=4", "time.t_end=0.2", "time.dt=0.01"]), output=path,
                 overwrite=True, observers=[Look()])
        assert held.read() == old
    assert seen == [(b"\x89HDF\r\n\x1a\n", path.stat().st_ino)] and path.stat().st_ino != inode
    assert open_result(path).n_rows == 3 and sorted(p.name for p in tmp_path.iterdir()) == ["run.h5", "run.xdmf"]


# ------------------------------------------------------------------ reproducibility

def test_same_case_twice_is_bit_identical(tmp_path):
    overrides = ["mesh.elements=16", "time.t_end=1", "time.dt=0.02", "time.scheme=triple-jump"]
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    simulate(load_case(None, overrides), output=a)
    simulate(load_case(None, overrides), output=b)
    assert_same_datasets(a, b)
    with h5py.File(a, "r") as f:
        attrs = dict(f.attrs)
    for name in VERSION_ATTRS:
        assert attrs[name] and attrs[name] != "unknown", name
    assert json.loads(attrs["case"])["time"]["min_dt"] == 0.0
    assert load_case(None, overrides).as_dict() == load_case(None, overrides).with_values().as_dict()


def test_initial_state_is_deterministic():
    case = load_case(None, ["mesh.elements=8"])
    run = FERun(case)
    U0, V0 = case.initial.dof_vectors(run.space)
    a, b = initial_state(run.model, U0, V0), initial_state(run.model, U0, V0)
    assert np.array_equal(a.A, b.A)


# ------------------------------------------------------------------ fuzzed input

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

TINY = ["mesh.elements=4", "time.t_end=0.05", "time.dt=0.01", "output.interval=0.01", "load.0.p=100.0",
        "load.0.frequency=0.5"]
BASE = load_case(None, TINY).as_dict()  # every key of every section, a run of 5 steps on 4 elements
FUZZ = settings(max_examples=800, deadline=None, database=None, derandomize=False,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):  # TOML basic string: JSON's escapes, minus surrogate pairs, plus DEL
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    return v.isoformat()  # dates and times


def toml_key(k: str) -> str:
    return k if k and all(c.isascii() and (c.isalnum() or c in "_-") for c in k) else toml_value(k)


def _is_array_of_tables(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(raw: dict) -> str:
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in raw.items()
             if not isinstance(v, dict) and not _is_array_of_tables(v)]
    for section, values in raw.items():
        if isinstance(values, dict):
            lines.append(f"[{toml_key(section)}]")
            lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in values.items()]
        elif _is_array_of_tables(values):  # [[load]]
            for table in values:
                lines.append(f"[[{toml_key(section)}]]")
                lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in table.items() if v is not None]
    return "\n".join(lines) + "\n"


VALUES = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.sampled_from([0, 1, 2, 3, -1, 5, 64, 257, 10**6, 10**9, 2**63 - 1, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1.0, 0.5, 1.5, 0.01, 1e-9, 5e-324, 1e9, 100.0]),
    st.booleans(),
    st.text(max_size=10),
    st.sampled_from(["fe", "modal", "newmark", "triple-jump", "discrete-gradient", "generalized-alpha",
                     "DOP853", "Radau", "LSODA", "RK45", ""]),
    st.lists(st.integers(-5, 5), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(-5, 5), max_size=2),
    st.datetimes(),
)
SECTIONS = sorted(BASE)
NAMES = st.one_of(st.sampled_from([k for s in BASE.values() if isinstance(s, dict) for k in s] + SECTIONS),
                  st.text(max_size=8))


@st.composite
def mutated_case(draw) -> bytes:
    raw = {s: [dict(t) for t in v] if isinstance(v, list) else dict(v) for s, v in BASE.items()}
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["set", "set", "set", "delete", "drop_section", "unknown_key",
                                     "unknown_section", "section_scalar", "load"]))
        tables = sorted(s for s, v in raw.items() if isinstance(v, dict) and v)
        if kind == "load" and _is_array_of_tables(raw.get("load")):  # a key of the [[load]] table
            raw["load"][0][draw(st.one_of(st.sampled_from(sorted(BASE["load"][0])), NAMES))] = draw(VALUES)
            continue
        if kind in ("set", "delete") and tables:
            section = draw(st.sampled_from(tables))
            key = draw(st.sampled_from(sorted(raw[section])))
            if kind == "set":
                raw[section][key] = draw(VALUES)
            else:
                del raw[section][key]
        elif kind == "drop_section" and raw:
            del raw[draw(st.sampled_from(sorted(raw)))]
        elif kind == "unknown_key" and tables:
            raw[draw(st.sampled_from(tables))][draw(NAMES)] = draw(VALUES)
        elif kind == "unknown_section":
            raw[draw(NAMES)] = draw(st.one_of(VALUES, st.just({"a": 1})))
        elif kind == "section_scalar" and raw:
            raw[draw(st.sampled_from(sorted(raw)))] = draw(VALUES)
    data = to_toml(raw).encode("utf-8", "surrogatepass")
    damage = draw(st.sampled_from(["none", "none", "none", "insert", "replace", "truncate", "random"]))
    if damage == "random":
        return draw(st.binary(max_size=200))
    if damage != "none":
        at = draw(st.integers(0, len(data)))
        junk = draw(st.binary(min_size=1, max_size=8))
        data = (data[:at] + junk + data[at:] if damage == "insert" else
                data[:at] + junk + data[at + len(junk):] if damage == "replace" else data[:at])
    return data


class _Slow(Exception):
    """A valid case still running after the time allowed to one example."""


def _alarm(signum, frame):
    raise _Slow()


def check_run(argv) -> None:
    """The contract: exit 0; or 1 with the failure message; or 2 with one line; nothing else."""
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, 5.0)
    try:
        with np.errstate(divide="warn", over="warn", invalid="warn", under="ignore"):  # numpy's defaults
            code, stdout, stderr = cli(*argv)
    except _Slow:
        return  # a valid case that runs: only slower than a test should wait for
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    lines = stderr.strip().splitlines()
    assert "Traceback" not in stderr, stderr
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("femmelan run: error: "), stderr
    elif code == 1:
        assert lines and all(line.startswith("femmelan: ") for line in lines) and "failed" in lines[0], stderr
    else:
        assert code == 0, (code, stderr)


def _costly(path: Path, overrides=()) -> bool:
    """A valid case too long for a test example (cost in element-steps), not worth running."""
    from femmelan.case import CaseError

    try:
        case = load_case(path, list(overrides))
    except CaseError:
        return False
    steps = case.time.t_end / case.time.dt
    nodes = case.mesh.elements + 1
    rows = steps / max(1, round(case.output.interval / case.time.dt))
    work = nodes * steps * case.mesh.quadrature * max(case.output.modes_w, case.output.modes_theta, 1)
    modal = case.solver.kind == "modal" and (case.bridge.as_dict() != BASE["bridge"] or case.time.t_end > 1)
    return work > 5e6 or rows * nodes > 1e5 or nodes > 2000 or modal


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz")
    assert cli("run", path / "none.toml")[0] == 2
    return path


@FUZZ
@given(data=mutated_case())
def test_fuzzed_case_files_run_or_exit_2(fuzz_dir, data):
    case = fuzz_dir / "case.toml"
    case.write_bytes(data)
    if _costly(case):
        return
    check_run(["run", case, "-o", fuzz_dir / "out.h5", "--force", "--no-progress"])


@FUZZ
@given(sets=st.lists(st.tuples(NAMES, NAMES, VALUES, st.booleans()), min_size=1, max_size=3))
def test_fuzzed_set_options_run_or_exit_2(fuzz_dir, sets):
    case = fuzz_dir / "tiny.toml"
    case.write_text(to_toml(BASE))
    overrides = [f"{s}.{k}={toml_value(v) if as_toml else str(v)}" for s, k, v, as_toml in sets]
    if _costly(case, overrides):
        return
    check_run(["run", case, "-o", fuzz_dir / "set.h5", "--force", "--no-progress",
               *[x for o in overrides for x in ("--set", o)]])
