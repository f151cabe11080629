"""HDF5 result files and their XDMF index: layout, values, crash safety, reader errors.

The truths compared against are independent of the writer: the DOF layout
``[w, w_x, θ, θ_x]`` per node (femmelan.fem.space docstring), the initial sine
amplitudes of MODEL.md §5, the model's energy, the package versions, and a run that
completed (for the rows a killed run must hold).
"""

from __future__ import annotations

import importlib.metadata
import json
import shutil
import signal
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest

from femmelan import __version__
from femmelan.bridge import PARAMETERS
from femmelan.case import Case, load_case
from femmelan.io import HDF5Writer, OutputExistsError, ResultFileError, open_result
from femmelan.io import writer as writer_module
from femmelan.monitors import Observer
from femmelan.model import ENERGY_TERMS
from femmelan.simulation import SimulationError, build_model, simulate

OVERRIDES = ["mesh.elements=64", "time.t_end=2", "time.dt=0.01", "output.interval=0.1",
             "output.flush_interval=0"]  # every row flushed as it is made
N_EL, ROWS, EVERY = 64, 21, 10  # 200 steps, a row every 10 steps
OFFSET = {"w": 0, "w_x": 1, "theta": 2, "theta_x": 3}  # DOF layout of femmelan.fem.space
FIELD_SOURCE = {"w": ("U", "w"), "w_x": ("U", "w_x"), "theta": ("U", "theta"), "theta_x": ("U", "theta_x"),
                "w_t": ("V", "w"), "theta_t": ("V", "theta")}
FIELD_UNITS = {"w": "m", "w_x": "-", "theta": "rad", "theta_x": "rad/m", "w_t": "m/s", "theta_t": "rad/s"}


@pytest.fixture(scope="module")
def case() -> Case:
    return load_case(None, OVERRIDES)


@pytest.fixture(scope="module")
def run(case, tmp_path_factory):
    """A completed run: (path of run.h5, Result)."""
    path = tmp_path_factory.mktemp("run") / "run.h5"
    result = simulate(case, output=path)
    return path, result


@pytest.fixture(scope="module")
def h5(run):
    with h5py.File(run[0], "r") as f:
        yield f


def nodal(vectors: np.ndarray, dof: str) -> np.ndarray:
    """Nodal values of one DOF kind from DOF vectors (rows, 4 n)."""
    return vectors[:, OFFSET[dof]::4]


# ------------------------------------------------------------------ layout and values

def test_rows_time_and_step(h5, run):
    assert run[1].status == "completed"
    assert h5["time"].shape == (ROWS,) and h5["time"].maxshape == (None,)
    np.testing.assert_allclose(h5["time"][:], 0.1 * np.arange(ROWS), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(h5["step"][:], EVERY * np.arange(ROWS))
    assert h5["time"].attrs["units"] == "s"
    np.testing.assert_allclose(h5["mesh/x"][:], np.linspace(0, 853.44, N_EL + 1), rtol=1e-15)
    assert h5["mesh/x"].attrs["units"] == "m"


@pytest.mark.parametrize("name", list(FIELD_SOURCE))
def test_fields_are_the_nodal_dofs_of_the_state(h5, name):
    vector, dof = FIELD_SOURCE[name]
    ds = h5[f"fields/{name}"]
    assert ds.shape == (ROWS, N_EL + 1) and ds.maxshape == (None, N_EL + 1)
    assert ds.chunks[1:] == (N_EL + 1,) and ds.chunks[0] >= 1 and ds.fletcher32
    assert ds.attrs["units"] == FIELD_UNITS[name]
    np.testing.assert_array_equal(ds[:], nodal(h5[f"state/{vector}"][:], dof))


def test_state_and_modal_shapes(h5):
    for name in ("U", "V"):
        assert h5[f"state/{name}"].shape == (ROWS, 4 * (N_EL + 1))
        assert h5[f"state/{name}"].dtype == np.float64
        assert list(h5[f"state/{name}"].attrs["dof_names"]) == sorted(OFFSET, key=OFFSET.get)
    assert h5["modal/w"].shape == (ROWS, 20) and h5["modal/w"].attrs["units"] == "m"
    assert h5["modal/theta"].shape == (ROWS, 8) and h5["modal/theta"].attrs["units"] == "rad"
    np.testing.assert_array_equal(h5["modal/w"].attrs["k"], np.arange(1, 21))
    np.testing.assert_array_equal(h5["modal/theta"].attrs["k"], np.arange(1, 9))


def test_initial_modal_amplitudes(h5, case):
    """Row 0 holds MODEL.md §5's data: θ̄_k = ε a (k ≤ 4), 0 beyond; w̄_9 = a, w̄_k = ε a (k ≤ 10).

    Only the Hermite interpolation of the sine series errs, O(h⁴): 2e-6 relative for
    θ̄ and 5e-5 for the short w̄_9 wave at 64 elements."""
    a, small = 3.87, 1e-3 * 3.87
    theta_ref = np.r_[np.full(4, small), np.zeros(4)]
    np.testing.assert_allclose(h5["modal/theta"][0], theta_ref, rtol=0, atol=1e-5 * small)
    w_ref = np.r_[np.full(10, small), np.zeros(10)]
    w_ref[8] = a
    np.testing.assert_allclose(h5["modal/w"][0], w_ref, rtol=0, atol=2e-4 * a)


def test_energy_row0_is_the_model_energy(h5, case):
    model = build_model(case)
    U0, V0 = case.initial.dof_vectors(model.space)
    np.testing.assert_allclose(h5["energy/total"][0], model.energy(U0, V0), rtol=1e-12)
    assert set(h5["energy"]) == {*ENERGY_TERMS, "total", "dissipated", "external_work"}
    assert not h5["energy/dissipated"][:].any() and not h5["energy/external_work"][:].any()  # undamped, unloaded
    terms = sum(h5[f"energy/{t}"][:] for t in ENERGY_TERMS)
    np.testing.assert_allclose(terms, h5["energy/total"][:], rtol=1e-12)
    for term in h5["energy"].values():
        assert term.attrs["units"] == "J" and term.shape == (ROWS,)


def test_every_dataset_has_units(h5):
    missing = []
    h5.visititems(lambda name, obj: missing.append(name)
                  if isinstance(obj, h5py.Dataset) and "units" not in obj.attrs else None)
    assert missing == []


def test_root_attributes(h5, case, run):
    attrs = h5.attrs
    assert attrs["status"] == "completed"
    assert attrs["femmelan_version"] == __version__
    for key, dist in {"numpy": "numpy", "scipy": "scipy", "scikit_fem": "scikit-fem", "h5py": "h5py"}.items():
        assert attrs[f"{key}_version"] == importlib.metadata.version(dist)
    assert attrs["python_version"] == ".".join(map(str, sys.version_info[:3]))
    assert attrs["hdf5_version"] == h5py.version.hdf5_version
    assert attrs["created"].startswith("20") and "finished" in attrs
    assert Case.from_json(attrs["case"]) == case
    summary = json.loads(attrs["summary"])
    assert summary["status"] == "completed" and summary["steps"] == 200
    assert summary["energy"]["initial"] == pytest.approx(h5["energy/total"][0], rel=1e-12)


def test_bridge_group_has_values_and_units(h5, case):
    bridge = h5["bridge"].attrs
    for name, (unit, _) in PARAMETERS.items():
        assert bridge[name] == getattr(case.bridge, name)
        assert bridge[f"units/{name}"] == unit
    for name, (value, unit) in case.bridge.derived().items():
        assert bridge[name] == pytest.approx(value, rel=1e-15)
        assert bridge[f"units/{name}"] == unit


def test_file_format_readable_by_old_hdf5(run):
    """Default (earliest) format, no SWMR: the superblock version is 0 (HDF5 1.8 readable)."""
    with open(run[0], "rb") as fh:
        head = fh.read(9)
    assert head[:8] == b"\x89HDF\r\n\x1a\n" and head[8] == 0


def test_ribbon_points(h5, case):
    ell = case.bridge.ell
    w, theta, x = h5["fields/w"][:], h5["fields/theta"][:], h5["mesh/x"][:]
    pts = h5["xdmf/ribbon_points"][:]
    n = x.size
    assert pts.shape == (ROWS, 2 * n, 3)
    for side, sign in ((slice(0, n), 1.0), (slice(n, 2 * n), -1.0)):
        np.testing.assert_array_equal(pts[:, side, 0], np.broadcast_to(x, (ROWS, n)))
        np.testing.assert_array_equal(pts[:, side, 1], sign * ell)
        np.testing.assert_allclose(pts[:, side, 2], -(w + sign * ell * np.sin(theta)), rtol=1e-14, atol=1e-14)


# ------------------------------------------------------------------ the reader

def test_reader_returns_what_the_file_holds(run, h5, case):
    result = open_result(run[0])
    assert result.n_rows == ROWS and result.status == "completed"
    np.testing.assert_array_equal(result.time, h5["time"][:])
    np.testing.assert_array_equal(result.modal["theta"], h5["modal/theta"][:])
    np.testing.assert_array_equal(result.energy["total"], h5["energy/total"][:])
    np.testing.assert_array_equal(result.field("theta"), h5["fields/theta"][:])
    np.testing.assert_array_equal(result.field("w", -1), h5["fields/w"][ROWS - 1])
    np.testing.assert_array_equal(result.fields["w_t"], h5["fields/w_t"][:])
    U, V = result.state(3)
    np.testing.assert_array_equal(U, h5["state/U"][3])
    np.testing.assert_array_equal(V, h5["state/V"][3])
    assert result.case == case
    assert result.bridge["ell"] == (case.bridge.ell, "m")
    assert result.summary["steps"] == 200


def test_without_fields_and_xdmf(tmp_path, h5):
    """fields=False, xdmf=False: no /fields, no /xdmf, no .xdmf; the reader rebuilds fields from /state."""
    path = tmp_path / "lean.h5"
    simulate(load_case(None, OVERRIDES + ["output.fields=false", "output.xdmf=false"]), output=path)
    assert not path.with_suffix(".xdmf").exists()
    with h5py.File(path, "r") as f:
        assert "fields" not in f and "xdmf" not in f and f["state/U"].shape[0] == ROWS
    result = open_result(path)
    for name in FIELD_SOURCE:
        np.testing.assert_array_equal(result.field(name), h5[f"fields/{name}"][:])


def test_failed_run_is_recorded(tmp_path):
    """A Newton failure ends the run; finish() still writes the status and summary."""
    path = tmp_path / "failed.h5"
    case = load_case(None, OVERRIDES + ["time.max_iterations=1", "time.tol_residual=1e-300",
                                        "time.tol_increment=1e-300"])
    with pytest.raises(SimulationError):
        simulate(case, output=path)
    result = open_result(path)
    assert result.status.startswith("failed")
    assert result.n_rows == 1 and result.time[0] == 0.0
    assert result.summary["status"] == result.status


# ------------------------------------------------------------------ XDMF

class SlabReader(meshio.xdmf.TimeSeriesReader):
    """meshio's reader plus HyperSlab DataItems (meshio 5.3.5 has none): slice the
    source dataset with the (start, stride, count) rows of the XDMF 3 spec."""

    def _read_data_item(self, data_item):
        if data_item.get("ItemType") != "HyperSlab":
            return super()._read_data_item(data_item)
        selection, source = list(data_item)
        start, stride, count = super()._read_data_item(selection).astype(int)
        data = super()._read_data_item(source)
        index = tuple(slice(a, a + s * c, s) for a, s, c in zip(start, stride, count))
        return data[index].reshape([int(d) for d in data_item.get("Dimensions").split()])


def expected_quads(n_el: int) -> np.ndarray:
    n = n_el + 1
    return np.array([[n + i, n + i + 1, i + 1, i] for i in range(n_el)])


def read_xdmf(path: Path):
    """(times, cells, [(points, point_data)] per step) through meshio."""
    with SlabReader(path) as reader:
        _, cells = reader.read_points_cells()
        steps = []
        for k in range(reader.num_steps):
            t, point_data, _ = reader.read_data(k)
            geometry = reader.collection[k].find("Geometry")[0]
            steps.append((t, reader._read_data_item(geometry), point_data))
    return cells, steps


def test_xdmf_read_back_by_meshio(run, h5, case):
    cells, steps = read_xdmf(run[0].with_suffix(".xdmf"))
    assert len(steps) == ROWS
    assert len(cells) == 1 and cells[0].type == "quad"
    np.testing.assert_array_equal(cells[0].data, expected_quads(N_EL))
    ell = case.bridge.ell
    for k, (t, points, data) in enumerate(steps):
        assert t == h5["time"][k]
        w, theta = h5["fields/w"][k], h5["fields/theta"][k]
        np.testing.assert_array_equal(points, h5["xdmf/ribbon_points"][k])
        np.testing.assert_array_equal(data["w"], np.r_[w, w])
        np.testing.assert_array_equal(data["theta"], np.r_[theta, theta])
        np.testing.assert_allclose(data["deflection"], np.r_[w + ell * np.sin(theta), w - ell * np.sin(theta)],
                                   rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(points[:, 2], -data["deflection"], rtol=0, atol=1e-14)


def test_xdmf_xml_is_consistent_with_the_h5(run, h5):
    xdmf = run[0].with_suffix(".xdmf")
    root = ET.parse(xdmf).getroot()
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    (collection,) = root.find("Domain")
    assert collection.get("GridType") == "Collection" and collection.get("CollectionType") == "Temporal"
    grids = list(collection)
    assert len(grids) == ROWS
    np.testing.assert_array_equal([float(g.find("Time").get("Value")) for g in grids], h5["time"][:])
    for k, grid in enumerate(grids):
        topology = grid.find("Topology")
        assert topology.get("TopologyType") == "Quadrilateral" and int(topology.get("NumberOfElements")) == N_EL
        for item in grid.iter("DataItem"):
            dims = [int(d) for d in item.get("Dimensions").split()]
            if item.get("Format") == "HDF":
                name, dataset = item.text.split(":")
                assert name == "run.h5"  # relative: the pair can be moved together
                assert list(h5[dataset].shape) == dims
            elif item.get("ItemType") == "HyperSlab":
                selection, source = list(item)
                start, stride, count = np.array(selection.text.split(), dtype=int).reshape(3, -1)
                full = [int(d) for d in source.get("Dimensions").split()]
                assert np.prod(count) == np.prod(dims) and np.all(stride == 1)
                assert np.all(start + count <= full)
                if len(full) > 2 or full[0] == ROWS:  # per-row slabs select row k
                    assert start[0] == k and count[0] == 1


def test_xdmf_pair_can_be_moved(run, tmp_path):
    for suffix in (".h5", ".xdmf"):
        shutil.copy(run[0].with_suffix(suffix), tmp_path / f"run{suffix}")
    _, steps = read_xdmf(tmp_path / "run.xdmf")
    assert len(steps) == ROWS


def test_xdmf_opens_in_vtk(run, h5):
    """ParaView's "XDMF Reader" (vtkXdmfReader): every step, its geometry and point data."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkXdmfReader()
    reader.SetFileName(str(run[0].with_suffix(".xdmf")))
    reader.UpdateInformation()
    times = reader.GetOutputInformation(0).Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    np.testing.assert_allclose(times, h5["time"][:])
    for k in (0, ROWS // 2, ROWS - 1):
        reader.UpdateTimeStep(times[k])
        grid = reader.GetOutputDataObject(0)
        assert grid.GetNumberOfCells() == N_EL
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetPoints().GetData()), h5["xdmf/ribbon_points"][k])
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetPointData().GetArray("theta")), h5["xdmf/theta"][k])


# ------------------------------------------------------------------ crash safety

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

simulate(load_case(None, {overrides!r}), output={path!r}, observers=[Kill()])
"""


@pytest.mark.parametrize("kill_step", [50, 57])
def test_sigkill_leaves_a_readable_file(tmp_path, kill_step, h5):
    """Killed at step k: the file opens, holds the rows of steps 0, 10, …, <= k (the
    writer observes before the killer), equal to a completed run's, and says "running"."""
    path = tmp_path / "killed.h5"
    code = textwrap.dedent(KILL_SCRIPT.format(step=kill_step, overrides=OVERRIDES, path=str(path)))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    rows = kill_step // EVERY + 1
    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "running"
        assert f["time"].shape == (rows,) and f["fields/w"].shape[0] == rows
        np.testing.assert_array_equal(f["step"][:], EVERY * np.arange(rows))
        np.testing.assert_allclose(f["state/U"][:], h5["state/U"][:rows], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(f["energy/total"][:], h5["energy/total"][:rows], rtol=1e-12)
    result = open_result(path)
    assert result.status == "running" and result.n_rows == rows
    grids = list(ET.parse(path.with_suffix(".xdmf")).getroot().find("Domain")[0])
    assert len(grids) == rows
    _, steps = read_xdmf(path.with_suffix(".xdmf"))
    np.testing.assert_array_equal(steps[-1][2]["theta"][: N_EL + 1], h5["fields/theta"][rows - 1])


def test_reader_ignores_a_partial_row(tmp_path, run):
    """A kill in the middle of a row leaves the datasets written first one row longer."""
    path = tmp_path / "partial.h5"
    shutil.copy(run[0], path)
    with h5py.File(path, "r+") as f:
        for name in ("state/U", "state/V", "modal/w"):
            f[name].resize(ROWS + 1, axis=0)
    result = open_result(path)
    assert result.n_rows == ROWS and result.modal["w"].shape[0] == ROWS
    assert result.state(-1)[0].shape == (4 * (N_EL + 1),)
    np.testing.assert_array_equal(result.state(-1)[0], open_result(run[0]).state(-1)[0])


# ------------------------------------------------------------------ overwriting

def test_overwrite_refused(tmp_path, case):
    path = tmp_path / "run.h5"
    path.write_bytes(b"precious")
    before = path.stat()
    with pytest.raises(OutputExistsError, match="--force") as err:
        HDF5Writer(path)
    assert str(path) in str(err.value)
    with pytest.raises(OutputExistsError):
        simulate(case, output=path)
    assert path.read_bytes() == b"precious" and path.stat().st_mtime_ns == before.st_mtime_ns
    assert not path.with_suffix(".xdmf").exists()
    assert isinstance(err.value, FileExistsError)


def test_stale_xdmf_refused(tmp_path):
    path = tmp_path / "run.h5"
    path.with_suffix(".xdmf").write_text("old")
    with pytest.raises(OutputExistsError, match="run.xdmf"):
        HDF5Writer(path)
    HDF5Writer(path, xdmf=False)  # no index written: nothing to clash with


def test_overwrite_replaces(tmp_path, case):
    path = tmp_path / "run.h5"
    path.write_bytes(b"old")
    path.with_suffix(".xdmf").write_text("old")
    short = load_case(None, OVERRIDES + ["time.t_end=0.2"])
    simulate(short, output=path, overwrite=True)
    assert open_result(path).n_rows == 3
    assert len(list(ET.parse(path.with_suffix(".xdmf")).getroot().find("Domain")[0])) == 3


# ------------------------------------------------------------------ reader errors

def assert_clear(err: pytest.ExceptionInfo, path: Path, reason: str) -> None:
    message = str(err.value)
    assert reason in message and str(path) in message and "\n" not in message
    # no h5py/OSError traceback chained to it
    assert err.value.__cause__ is None
    assert err.value.__context__ is None or err.value.__suppress_context__


def test_reader_missing_file(tmp_path):
    path = tmp_path / "nothing.h5"
    with pytest.raises(ResultFileError) as err:
        open_result(path)
    assert_clear(err, path, "does not exist")


def test_reader_directory(tmp_path):
    with pytest.raises(ResultFileError) as err:
        open_result(tmp_path)
    assert_clear(err, tmp_path, "is a directory")


def test_reader_garbage(tmp_path):
    path = tmp_path / "garbage.h5"
    path.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(ResultFileError) as err:
        open_result(path)
    assert_clear(err, path, "not an HDF5 file")


def test_reader_truncated(tmp_path, run):
    path = tmp_path / "truncated.h5"
    data = run[0].read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultFileError) as err:
        open_result(path)
    assert_clear(err, path, "truncated or corrupt")


@pytest.mark.parametrize("content", ["dataset", "time_only"])
def test_reader_foreign_hdf5(tmp_path, content):
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("time" if content == "time_only" else "data", data=np.arange(3.0), dtype=np.float64)
    with pytest.raises(ResultFileError) as err:
        open_result(path)
    assert_clear(err, path, "not a femmelan result")


def test_writer_needs_the_h5_name(tmp_path):
    with pytest.raises(ValueError, match="HDF5"):
        HDF5Writer(tmp_path / "run.xdmf")


class StopAt(Observer):
    def __init__(self, step):
        self.step = step

    def update(self, state, row):
        return state.step >= self.step


def test_stopped_run(tmp_path):
    path = tmp_path / "stopped.h5"
    simulate(load_case(None, OVERRIDES), output=path, observers=[StopAt(15)])
    result = open_result(path)
    assert result.status == "stopped by an observer"
    assert result.n_rows == len(result.step) and result.step[0] == 0 and result.step[-1] <= 15


# ------------------------------------------------------------------ the background writer

def test_background_blocks_write_the_same_file(tmp_path, run, monkeypatch):
    """With a tiny cadence the rows go to disk in many blocks written by the writer's thread
    (some rows wait while it is busy): the file and the index are those of the synchronous
    writer (``flush_interval = 0``, the module's run), bit for bit."""
    handed = []
    submit = writer_module.BlockThread.submit
    monkeypatch.setattr(writer_module.BlockThread, "submit",
                        lambda self, block: handed.append(submit(self, block)) or handed[-1])
    path = tmp_path / "run.h5"
    simulate(load_case(None, [*OVERRIDES[:-1], "output.flush_interval=1e-6"]), output=path)
    assert handed.count(True) >= 2
    with h5py.File(path, "r") as new, h5py.File(run[0], "r") as old:
        names = []
        old.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        for name in names:
            x, y = new[name][()], old[name][()]
            assert x.dtype == y.dtype and x.shape == y.shape, name
            assert x.tobytes() == y.tobytes(), name
    assert path.with_suffix(".xdmf").read_text() == run[0].with_suffix(".xdmf").read_text()


def test_background_write_error_is_raised_and_leaves_no_gap(tmp_path, monkeypatch):
    """A block the thread cannot write raises in the run (here from the 3rd block on); no
    later block is written, so the file holds complete rows 0 … k on the output grid."""
    calls = {"blocks": 0}
    append = writer_module.append_rows

    def failing(ds, rows):
        if ds.name == "/state/U":
            calls["blocks"] += 1
        if calls["blocks"] >= 3:
            raise OSError("disk full (test)")
        append(ds, rows)

    monkeypatch.setattr(writer_module, "append_rows", failing)
    path = tmp_path / "broken.h5"
    with pytest.raises(OSError, match="disk full"):
        simulate(load_case(None, [*OVERRIDES[:-1], "output.flush_interval=1e-6"]), output=path)
    result = open_result(path)
    assert 2 <= result.n_rows < ROWS
    np.testing.assert_array_equal(result.step, EVERY * np.arange(result.n_rows))


def test_series_datasets_go_into_their_parent_groups(tmp_path):
    """``Series.create`` puts each dataset under its parent group, made once and shared
    through ``groups``: nested, top-level with a slash and top-level without one."""
    from femmelan.io.series import Series

    groups = {}
    with h5py.File(tmp_path / "s.h5", "w") as f:
        for path in ("/energy/total", "/energy/kinetic", "/time", "step", "validity/min_hanger_ratio"):
            ds = Series(path, (), np.float64, "-", lambda r: 0.0).create(f, groups)
            assert ds.name == "/" + path.lstrip("/") and ds.shape == (0,) and ds.attrs["units"] == "-"
        assert set(f) == {"energy", "time", "step", "validity"} and set(f["energy"]) == {"total", "kinetic"}
    assert set(groups) == {"/energy", "", "validity"}


def test_a_row_buffer_grows_keeps_its_values_and_hands_its_capacity_on():
    """``RowBuffer``: rows taken past its capacity keep their values (copied when taken),
    ``emptied()`` starts with the grown capacity and shares no memory with the buffer before
    (the writer's thread may still be writing that one)."""
    from types import SimpleNamespace

    from femmelan.io.series import RowBuffer, Series

    series = [Series("/state/U", (3,), np.float64, "m", lambda r: r.U), Series("/step", (), np.int64, "-", lambda r: r.step)]
    buffer = RowBuffer(series, capacity=2)
    U = np.zeros(3)
    for k in range(37):
        U[:] = k  # one array reused by the source: the buffer must have copied each row
        buffer.add(SimpleNamespace(U=U, step=k))
    assert len(buffer) == 37 and buffer.capacity == 64
    np.testing.assert_array_equal(buffer.column("/step"), np.arange(37))
    np.testing.assert_array_equal(buffer.column("/state/U"), np.repeat(np.arange(37.0), 3).reshape(37, 3))
    fresh = buffer.emptied()
    assert len(fresh) == 0 and fresh.capacity == 64
    fresh.add(SimpleNamespace(U=np.full(3, -1.0), step=-1))
    assert not np.shares_memory(fresh.columns["/state/U"], buffer.columns["/state/U"])
    assert buffer.column("/step")[0] == 0 and fresh.column("/step").tolist() == [-1]


def test_a_slow_index_is_rewritten_when_due_and_always_at_the_end(tmp_path, run, monkeypatch):
    """The XDMF index is rewritten whole, so its cost grows with the rows: one slower than
    ``INDEX_QUICK`` waits ``INDEX_SPACING`` times its duration.  Made "slow" at once
    (``INDEX_QUICK = 0``, a huge spacing), a run that flushes every row rewrites its index
    once during the run (the first row's) and once at the end, where it lists every row,
    as the index of the module's run (rewritten with every row) does."""
    monkeypatch.setattr(writer_module, "INDEX_QUICK", 0.0)
    monkeypatch.setattr(writer_module, "INDEX_SPACING", 1e9)
    listed = []
    write = writer_module._xdmf.XdmfIndex.write
    monkeypatch.setattr(writer_module._xdmf.XdmfIndex, "write", lambda self: listed.append(self.n_rows) or write(self))
    path = tmp_path / "run.h5"
    simulate(load_case(None, OVERRIDES), output=path)
    assert listed == [1, ROWS]  # the first row (the index took no time yet), then the end
    assert path.with_suffix(".xdmf").read_text() == run[0].with_suffix(".xdmf").read_text()
