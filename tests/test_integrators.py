"""Newton–Newmark: exact rest, second order in time, energy error, clear failures."""
import numpy as np
import pytest

from femmelan.bridge import Bridge
from femmelan.fem import HermiteSpace
from femmelan.initial import ModalInitialData
from femmelan.integrators import SCHEMES, Newmark, NewtonError, NewtonSettings, initial_state, stream
from femmelan.model import Model


@pytest.fixture(scope="module")
def model32():
    b = Bridge()
    return Model(b, HermiteSpace(b.L, 32))


def run(model, dt, t_end, amplitude, scheme=None):
    U0, V0 = ModalInitialData(amplitude=amplitude).dof_vectors(model.space)
    s0 = initial_state(model, U0, V0)
    E0 = model.energy(s0.U, s0.V)
    max_dev = 0.0
    for s in stream((scheme or Newmark()).prepare(model, dt), s0, t_end):
        max_dev = max(max_dev, abs(model.energy(s.U, s.V) - E0))
    return s, E0, max_dev


def test_rest_stays_at_rest(model32):
    s, E0, _ = run(model32, 0.01, 10.0, 0.0)
    assert s.t == pytest.approx(10.0)
    assert np.abs(s.U[model32.space.dofs("w")]).max() < 1e-9
    assert np.abs(s.U[model32.space.dofs("theta")]).max() < 1e-9
    assert E0 == 0.0


def test_consistent_initial_acceleration(model32):
    U0, V0 = ModalInitialData(amplitude=2.0).dof_vectors(model32.space)
    s0 = initial_state(model32, U0, V0)
    from femmelan.fem import band_to_sparse
    residual = band_to_sparse(model32.mass_band) @ s0.A + model32.internal_force(s0.U)
    free = np.setdiff1d(np.arange(s0.U.size), model32.space.constrained)
    assert np.linalg.norm(residual[free]) < 1e-10 * model32.force_scale


def test_newmark_second_order_in_time(model32):
    """10 s at mode 9, a = 2 m (nonlinear), errors of dt against dt/2."""
    finals = {dt: run(model32, dt, 10.0, 2.0)[0].U for dt in (0.02, 0.01, 0.005, 0.0025)}
    errors = [np.abs(finals[dt] - finals[dt / 2]).max() for dt in (0.02, 0.01, 0.005)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((1.8 < orders) & (orders < 2.2)), orders
    assert errors[-1] < 5e-3  # m


def test_energy_error_falls_at_second_order_over_120s(model32):
    """Mode 9, a = 3.87 m over 120 s: the largest energy deviation against dt."""
    dts = np.array([0.02, 0.01, 0.005, 0.0025])
    devs = []
    for dt in dts:
        _, E0, dev = run(model32, dt, 120.0, 3.87)
        devs.append(dev / E0)
    slope = np.polyfit(np.log(dts), np.log(devs), 1)[0]
    assert 1.6 < slope < 2.4, (slope, devs)
    assert devs[-1] < 1e-3


def test_newton_failure_says_where(model32):
    scheme = Newmark(newton=NewtonSettings(max_iterations=2, tol_residual=1e-14, tol_increment=1e-14))
    with pytest.raises(NewtonError) as err:
        run(model32, 0.5, 5.0, 8.0, scheme)
    e = err.value
    assert e.step == 1 and e.t == 0.0 and e.dt == 0.5
    assert "step 1" in str(e) and "iteration limit" in str(e) and e.history.shape == (3, 2)
    assert np.all(np.isfinite(e.history[:, 0]))


@pytest.mark.parametrize("kwargs,key", [({"gamma": 0.4}, "gamma"), ({"beta": 0.1}, "beta"),
                                        ({"beta": float("nan")}, "beta")])
def test_bad_newmark_parameters(kwargs, key):
    with pytest.raises(ValueError, match=key):
        Newmark(**kwargs)


def test_registry_lists_newmark():
    assert SCHEMES["newmark"] is Newmark


def test_newton_accepts_round_off_floor_on_fine_mesh():
    """N = 4096, dt = 0.01 s: the increment stalls near 2e-10 m (cond K ~ h⁻⁴) above the
    1e-10 tolerance while the residual test holds; Newton must accept that floor."""
    b = Bridge()
    model = Model(b, HermiteSpace(b.L, 4096))
    U0, V0 = ModalInitialData().dof_vectors(model.space)
    stepper = Newmark(newton=NewtonSettings(tol_increment=1e-10)).prepare(model, 0.01)
    state = stepper.step(initial_state(model, U0, V0))
    assert state.newton_iterations <= 5
    assert stepper.history[state.newton_iterations, 0] <= 1e-9


@pytest.mark.parametrize("amplitude, dt", [(2.0, 0.01), (10.0, 0.05)], ids=["regular", "hard steps"])
def test_the_chord_step_takes_full_newtons_iterations_to_its_state(model32, amplitude, dt):
    """With ``reuse_factor`` (the default) an iteration in Newton's quadratic end game solves
    with the band factorization of the one before.  Each of 100 steps, made from the same
    state by both: the chord takes as many iterations as full Newton on regular steps
    (increments 1e-5 then 1e-12 m) and at most one more on hard ones (first increments of
    metres, where an ungated chord step diverged: 0 more measured), its state is full
    Newton's to 1e-3 tol_increment (the accepted iterates' errors), and the chord is taken
    (some states differ)."""
    U0, V0 = ModalInitialData(amplitude=amplitude).dof_vectors(model32.space)
    chord = Newmark(newton=NewtonSettings(keep_factor=False)).prepare(model32, dt)
    full = Newmark(newton=NewtonSettings(reuse_factor=False, keep_factor=False)).prepare(model32, dt)
    assert Newmark().newton.reuse_factor
    state = initial_state(model32, U0, V0)
    extra, differ, gap = 0, 0, 0.0
    for _ in range(100):  # (a = 10 m fails for both at step 108)
        a, b = chord.step(state), full.step(state)
        assert a.newton_iterations <= b.newton_iterations + 1
        extra += a.newton_iterations - b.newton_iterations
        differ += not np.array_equal(a.U, b.U)
        gap = max(gap, np.max(np.abs(a.U - b.U)))
        state = b
    assert gap <= 1e-3 * full.newton.settings.tol_increment
    assert differ > 0
    assert extra == 0 if amplitude == 2.0 else extra <= 5


@pytest.mark.parametrize("amplitude, dt", [(2.0, 0.01), (10.0, 0.05)], ids=["regular", "hard steps"])
def test_the_kept_factor_takes_each_step_to_full_newtons_state(model32, amplitude, dt):
    """With ``keep_factor`` (the default) the band factor of an earlier iterate serves the
    next steps (chord steps, gated).  Each of 100 steps made from full Newton's state by
    both: the kept factor's state is full Newton's within the increment tolerance (both
    accept iterates whose errors are below it), the anchor is kept over most regular steps
    (chord steps taken), and on hard steps (first increments of metres) the gate refuses
    it (a new anchor and full Newton for a while, the cooldown) and the steps still converge."""
    from femmelan.integrators.newton import KEEP_COOLDOWN_LEFT

    U0, V0 = ModalInitialData(amplitude=amplitude).dof_vectors(model32.space)
    kept = Newmark().prepare(model32, dt)
    full = Newmark(newton=NewtonSettings(reuse_factor=False, keep_factor=False)).prepare(model32, dt)
    assert Newmark().newton.keep_factor and not full.newton.keep.any()
    state = initial_state(model32, U0, V0)
    gap, same_anchor, cooled = 0.0, 0, 0
    for _ in range(100):  # (a = 10 m fails for both at step 108)
        anchor = kept.newton.anchor.copy()
        a, b = kept.step(state), full.step(state)
        gap = max(gap, np.max(np.abs(a.U - b.U)))
        same_anchor += np.array_equal(anchor, kept.newton.anchor)
        cooled += kept.newton.keep[KEEP_COOLDOWN_LEFT] > 0
        state = b
    assert gap <= full.newton.settings.tol_increment
    if amplitude == 2.0:
        assert same_anchor >= 80 and cooled == 0  # 88 measured (aged anchors dropped after 3 solves)
    else:
        assert cooled > 0


def test_a_kept_factor_rebuilt_from_its_anchor_gives_the_same_steps(model32):
    """The factor kept across steps is a function of its anchor: a second stepper handed the
    first one's ``keep`` state and ``anchor`` with the factor not built (as a run continued
    from an ensemble's member gets them) rebuilds it and makes the next steps bit for bit."""
    from femmelan.integrators.newton import KEEP_BUILT

    U0, V0 = ModalInitialData(amplitude=2.0).dof_vectors(model32.space)
    first, second = Newmark().prepare(model32, 0.01), Newmark().prepare(model32, 0.01)
    state = initial_state(model32, U0, V0)
    for _ in range(7):
        state = first.step(state)
    second.newton.keep[:] = first.newton.keep
    second.newton.keep[KEEP_BUILT] = 0
    second.newton.anchor[:] = first.newton.anchor
    a = b = state
    for _ in range(20):
        a, b = first.step(a), second.step(b)
        assert np.array_equal(a.U, b.U) and a.newton_iterations == b.newton_iterations


@pytest.mark.parametrize("keep, least", [(False, 100), (True, 20)], ids=["quadratic stop", "linear stop"])
def test_an_iterate_accepted_without_its_assembly_passes_the_residual_test(model32, keep, least):
    """Newton stops at an iterate in the quadratic regime (``quadratic_stop``) or, after a
    chord step on a factor kept across steps, in the linear one (``linear_stop``) without
    assembling its residual (history NaN there); assembled afterwards at the same state and
    right-hand side, that residual passes the test the stop skipped, and the iterate is
    converged: one more Newton solve from it moves it by round-off only."""
    from femmelan.integrators.newton import _assemble, solve_in

    U0, V0 = ModalInitialData(amplitude=2.0).dof_vectors(model32.space)
    stepper = Newmark(newton=NewtonSettings(keep_factor=keep)).prepare(model32, 0.01)
    settings, ws = stepper.newton.settings, stepper.newton.workspace
    state = initial_state(model32, U0, V0)
    skipped = 0
    for _ in range(200):
        state = stepper.step(state)
        if not np.isnan(stepper.history[state.newton_iterations, 0]):
            continue
        skipped += 1
        U, rhs = state.U.copy(), stepper._rhs.copy()
        f_ref = max(ws[4], np.linalg.norm(rhs))
        res, band, b, kc = (np.zeros_like(a) for a in ws[11:15])
        rnorm = _assemble(U, U, ws[0], ws[1], rhs, ws[2], ws[3], res, band, b, kc, False, ws[17], ws[18], False,
                          ws[19], ws[9], ws[10]) / f_ref
        assert rnorm <= settings.tol_residual
        U_more = U.copy()
        solve_in(U, U_more, rhs, ws)
        # converged to round-off (9e-16 m measured), not merely inside the tolerance: an iterate
        # accepted one Newton step early would move by about the last increment (~1e-9 m)
        assert np.max(np.abs(U_more - U)) <= 1e-3 * settings.tol_increment
    # the quadratic stop is the common case (every step here, 200 measured; residuals <= 2e-16);
    # the linear one where the kept factor's two chord steps suffice
    assert skipped >= least


def test_the_runs_direct_calls_of_the_compiled_loop_are_the_dispatchers():
    """A run calls its compiled loop through ``loop.DirectCall``: the first chunk through
    numba's dispatcher, the next ones the compiled overload directly.  The same chunks made
    through the dispatcher every time give the same states bit for bit, and a new key object
    (another validity table) goes through the dispatcher again."""
    from femmelan.case import load_case
    from femmelan.integrators import loop
    from femmelan.runners.fe import FERun

    case = load_case(None, ["mesh.elements=16", "time.dt=0.01", "time.t_end=1"])
    direct, dispatched = FERun(case), FERun(case)
    for run in (direct, dispatched):
        run.monitor.start(run.info)
    a = b = direct.initial
    for _ in range(3):
        a, _ = direct._chunk(a, 10)
        b, _ = dispatched._chunk(b, 10)
        dispatched._advance_call._entry = None  # every call through the dispatcher
        assert np.array_equal(a.U, b.U) and np.array_equal(a.V, b.V) and a.step == b.step
    call = direct._advance_call
    assert call._entry is not None and call._key is loop.NO_SAMPLING
    direct.validity.start(direct.info)
    direct._vd = other = direct.validity.loop_sampling(10)
    a, _ = direct._chunk(a, 10)
    assert call._key is other and call._entry is not None
