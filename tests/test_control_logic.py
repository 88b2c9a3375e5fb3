"""The fold-crossing controller without ROS: parameters, map choices, the state machine on
synthetic signals, and the closed loop with the model and the simulated coil driver."""
from __future__ import annotations

import math

import pytest

from capsule_control.crossing_map import CrossingEntry, CrossingMap, FlatPoint
from capsule_control.logic import Command, ControllerConfig, DriverInfo, FoldCrossingController, Phase
from capsule_control.params import ParameterError, load_file, repo_root

MAP_FILE = repo_root() / "config" / "crossing_map.yaml"


def small_map() -> CrossingMap:
    flat = [FlatPoint(0.15, 50.0, 0.020, 0.024), FlatPoint(0.20, 28.0, 0.042, 0.06),
            FlatPoint(0.19, 50.0, 0.008, 0.012), FlatPoint(0.15, 55.0, -0.020, -0.016),
            FlatPoint(0.25, 45.0, 0.030, 0.04)]
    crossing = [CrossingEntry(0.25, 14.0, 0.75, 0.8), CrossingEntry(0.20, 14.0, 0.5, 1.4),
                CrossingEntry(0.20, 90.0, 1.0, 0.1)]
    return CrossingMap(flat, crossing)


def driver(**kw) -> DriverInfo:
    d = dict(active=True, continuous_amplitude_limit=0.2, peak_amplitude_limit=0.25, boost_budget=2.0,
             frequency_min=10.0, frequency_max=80.0, applied_amplitude=0.0, applied_frequency=50.0)
    d.update(kw)
    return DriverInfo(**d)


# --- parameters -------------------------------------------------------------------------
def test_repo_parameter_file_is_valid_and_complete():
    """The file names every parameter of the table, each at its default (its header says so),
    and loads without a refusal."""
    import yaml

    from capsule_control.params import NODE_NAME, PARAMETERS, defaults
    path = repo_root() / "config" / "controller.yaml"
    raw = yaml.safe_load(path.read_text())[NODE_NAME]["ros__parameters"]
    assert sorted(raw) == sorted(PARAMETERS)
    assert raw == defaults()
    values = load_file(path)
    assert values == raw
    assert values["amplitude_limit"] == pytest.approx(0.20)
    assert values["peak_amplitude_limit"] == pytest.approx(0.25)


@pytest.mark.parametrize("text, name", [
    ("capsule_controller:\n  ros__parameters:\n    amplitude_limit: 12.0\n", "amplitude_limit"),
    ("capsule_controller:\n  ros__parameters:\n    kick_time: -1\n", "kick_time"),
    ("capsule_controller:\n  ros__parameters:\n    stall_speed: fast\n", "stall_speed"),
    ("capsule_controller:\n  ros__parameters:\n    attempts_per_candidate: 2.5\n", "attempts_per_candidate"),
    ("capsule_controller:\n  ros__parameters:\n    no_such_thing: 1\n", "no_such_thing"),
    ("capsule_controller:\n  ros__parameters:\n    peak_amplitude_limit: 0.1\n", "peak_amplitude_limit"),
    ("capsule_controller:\n  ros__parameters:\n    fixed_cruise: 1\n", "fixed_cruise"),
])
def test_invalid_parameter_file_is_refused_naming_the_parameter(tmp_path, text, name):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ParameterError) as exc:
        load_file(p)
    assert exc.value.name == name
    assert "allowed" in str(exc.value)


def test_parameter_file_for_another_node_is_refused(tmp_path):
    p = tmp_path / "other.yaml"
    p.write_text("capsule_sim:\n  ros__parameters:\n    fast: true\n")
    with pytest.raises(ValueError, match="no section for node"):
        load_file(p)


# --- map choices ------------------------------------------------------------------------
def test_cruise_is_the_best_robust_forward_point_within_the_limits_and_band():
    m = small_map()
    assert (m.cruise(0.2, 35, 55).amplitude, m.cruise(0.2, 35, 55).frequency) == (0.15, 50.0)
    assert m.cruise(0.2, 10, 80).frequency == 28.0          # faster, allowed when the band allows
    assert m.cruise(0.25, 35, 55).amplitude == 0.25          # a higher limit admits more
    assert m.back_off(0.2, 10, 80).frequency == 55.0         # the only robust backward point
    assert [e.key for e in m.candidates(0.25, 10, 80)] == [(0.25, 14.0), (0.20, 14.0)]  # 90 Hz out of band
    assert [e.key for e in m.candidates(0.2, 10, 80)] == [(0.20, 14.0)]


def test_repo_crossing_map_has_a_cruise_in_the_paper_band_and_kicks_within_the_driver():
    m = CrossingMap.load(MAP_FILE)
    c = m.cruise(0.2, 35.0, 55.0)
    assert c is not None and c.v_min > 0.01               # > 10 mm/s whatever mu (+-20%) and start
    assert m.candidates(0.25, 10.0, 80.0), "no crossing entry within the default driver limits"
    assert m.back_off(0.2, 10.0, 80.0) is not None


# --- state machine on synthetic signals ----------------------------------------------------
def feed(ctrl: FoldCrossingController, t0: float, t1: float, x_of_t, dt: float = 1e-3, info=None):
    t = t0
    while t < t1 - 1e-12:
        if info is not None:
            ctrl.on_driver_status(info(ctrl))
        ctrl.on_state(t, x_of_t(t), 0.0)
        t += dt
    return ctrl


def follow(ctrl):
    """A driver that applies what it is told at once (enough for the logic)."""
    cmd = ctrl.command
    if cmd is None:
        return driver()
    return driver(applied_amplitude=cmd.amplitude, applied_frequency=cmd.frequency)


def test_idle_until_the_driver_is_active_then_cruise():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), small_map())
    ctrl.on_driver_status(driver(active=False, state_label="inactive"))
    assert ctrl.on_state(0.0, 0.0, 0.0) is None and ctrl.phase == Phase.IDLE
    ctrl.on_driver_status(driver())
    assert ctrl.on_state(0.001, 0.0, 0.0) == Command(0.15, 50.0)
    assert ctrl.phase == Phase.CRUISE


def test_stall_engages_and_kicks_after_settling_at_zero_amplitude():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), small_map())
    seen: list[tuple[float, Command | None]] = []
    t = 0.0
    while t < 1.6:   # 20 mm/s until x = 8 mm (t = 0.4 s), then stuck there
        ctrl.on_driver_status(follow(ctrl))
        seen.append((t, ctrl.on_state(t, min(0.02 * t, 0.008), 0.0)))
        t += 1e-3
    ev = ctrl.events[0]
    assert ev.fold_position == pytest.approx(0.008, abs=1e-4)
    # progress over the last 0.4 s window falls below 2.5 mm/s * 0.4 s = 1 mm at 0.35 s after the stop
    assert 0.4 + 0.34 <= ev.t_engaged <= 0.4 + 0.4
    after = [(t, c) for t, c in seen if t >= ev.t_engaged]
    assert after[0][1] == Command(0.0, 14.0)                  # amplitude to zero at the kick frequency
    # the best entry, boost allowed, as a burst of kick_time synchronised to kick_phase
    kick = [t for t, c in after if c == Command(0.25, 14.0, 0.0, 4.9, 0.08)]
    assert kick and kick[0] - ev.t_engaged >= 0.3 - 1e-6      # settle_time at zero first
    # held for the burst, up to one period waiting for the phase, and the ramp down (kick_tail)
    held = 0.08 + 1 / 14.0 + 0.05
    assert kick[-1] - kick[0] == pytest.approx(held, abs=2e-3)
    # boost counted from the driver's applied amplitude (this fake driver applies the command as is)
    assert ctrl.boost_time_used == pytest.approx(held, abs=2e-3)
    assert seen[-1][1] == Command(0.15, 50.0) and ctrl.phase == Phase.CROSSING   # reset: cruise again


def test_crossing_is_recognised_from_progress_and_cruise_resumes():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), small_map())
    feed(ctrl, 0.0, 1.6, lambda t: min(0.02 * t, 0.008), info=follow)
    assert ctrl.phase == Phase.CROSSING
    feed(ctrl, 1.6, 2.0, lambda t: 0.008 + 0.1 * (t - 1.6), info=follow)   # past 8 + 30 mm
    assert ctrl.folds_crossed == 1 and ctrl.events[-1].t_cleared is not None
    assert ctrl.phase in (Phase.CROSSED, Phase.CRUISE)
    assert ctrl.command.frequency == 50.0


def test_backward_drift_from_rest_is_not_a_fold():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), small_map())
    feed(ctrl, 0.0, 2.0, lambda t: -0.01 * t, info=follow)          # backwards from rest
    assert ctrl.phase == Phase.CRUISE and not ctrl.events
    feed(ctrl, 2.0, 3.0, lambda t: -0.02, info=follow)               # then standing still
    assert ctrl.phase == Phase.CRUISE and not ctrl.events
    # forward by more than min_progress (2 mm) since cruise began, then a stall: a fold
    feed(ctrl, 3.0, 4.5, lambda t: min(-0.02 + 0.02 * (t - 3.0), -0.015), info=follow)
    assert ctrl.events and ctrl.phase == Phase.CROSSING


def test_crossing_needs_the_whole_capsule_past_the_fold_not_7_mm():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), small_map())
    assert ctrl.cfg.clear_distance == pytest.approx(0.03)            # >= L + 2R + 2 w_max
    feed(ctrl, 0.0, 1.6, lambda t: min(0.02 * t, 0.008), info=follow)
    feed(ctrl, 1.6, 1.8, lambda t: 0.008 + 0.1 * (t - 1.6), info=follow)   # to 28 mm: on the fold
    assert ctrl.folds_crossed == 0 and ctrl.phase == Phase.CROSSING
    feed(ctrl, 1.8, 1.95, lambda t: 0.028 + 0.1 * (t - 1.8), info=follow)  # past 8 + 30 mm
    assert ctrl.folds_crossed == 1


def test_boost_only_where_it_buys_success():
    cmap = small_map()
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), cmap)
    ctrl.on_driver_status(driver())
    assert ctrl._candidates()[0][0].key == (0.25, 14.0)     # 75 % against 50 %: worth the boost
    cmap.crossing = [CrossingEntry(0.22, 12.0, 1.0, 0.70, first_kick=1.0),
                     CrossingEntry(0.20, 12.0, 1.0, 0.71, first_kick=1.0)]
    assert ctrl._candidates()[0][0].key == (0.20, 12.0)     # as good within the continuous limit


def test_kicks_start_at_the_entry_phase_then_step_within_the_spread():
    cmap = small_map()
    cmap.crossing = [CrossingEntry(0.18, 12.0, 1.0, 0.5, start_phase=1.0)]
    ctrl = FoldCrossingController(ControllerConfig.from_mapping({"reset_timeout": 0.2}), cmap)
    phases = []
    t = 0.0
    while t < 4.0:   # stuck at 8 mm: every attempt fails, the controller tries again
        ctrl.on_driver_status(follow(ctrl))
        c = ctrl.on_state(t, min(0.02 * t, 0.008), 0.0)
        if c is not None and c.amplitude > 0 and c.frequency == 12.0 and (not phases or phases[-1] != c.start_phase):
            phases.append(c.start_phase)
            assert c.burst_time == 0.08
        t += 1e-3
    # golden-ratio steps of the 1 rad spread around the entry's phase: 1 + ((k 0.618 + 0.5) mod 1 - 0.5)
    expect = [1.0 + ((k * 0.6180339887498949 + 0.5) % 1.0 - 0.5) for k in range(len(phases))]
    assert len(phases) >= 3 and phases == pytest.approx(expect, abs=1e-12)


def test_cruise_starts_at_the_phase_the_map_scanned_for_that_cruise_point():
    cmap = small_map()
    cmap.meta["cruise"] = {"amplitude": 0.15, "frequency": 50.0, "start_phase": 4.712389}
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), cmap)
    ctrl.on_driver_status(driver())
    assert ctrl.on_state(0.0, 0.0, 0.0) == Command(0.15, 50.0, 0.0, 4.712389)
    off = FoldCrossingController(ControllerConfig.from_mapping({"cruise_phase_sync": False}), cmap)
    off.on_driver_status(driver())
    assert off.on_state(0.0, 0.0, 0.0) == Command(0.15, 50.0)
    # a phase scanned for another point is not used for this one
    cmap.meta["cruise"]["frequency"] = 48.0
    other = FoldCrossingController(ControllerConfig.from_mapping(), cmap)
    other.on_driver_status(driver())
    assert other.on_state(0.0, 0.0, 0.0) == Command(0.15, 50.0)


def test_map_phase_choice_is_the_middle_of_the_best_run():
    from capsule_analysis.mapgen import _best_phase
    ps = [round(2 * math.pi * k / 8, 6) for k in range(8)]
    assert _best_phase(dict(zip(ps, [0, 0, 0, 0, .5, 1, 1, 1]))) == pytest.approx(ps[6])
    # the run wraps around: phases 5, 6, 7, 0 -> the lower middle, 6 (a grid phase: it was run)
    assert _best_phase(dict(zip(ps, [1, 0, 0, 0, 0, 1, 1, 1]))) == ps[6]
    assert _best_phase(dict(zip(ps, [.25, .5, 0, .5, .5, .5, 0, 0]))) == pytest.approx(ps[4])


def test_no_boost_when_the_budget_is_short():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), small_map())
    kicks = set()
    t = 0.0
    while t < 1.6:
        c = ctrl.command
        ctrl.on_driver_status(driver(boost_budget=0.05, applied_amplitude=c.amplitude if c else 0.0,
                                     applied_frequency=c.frequency if c else 50.0))
        cmd = ctrl.on_state(t, min(0.02 * t, 0.008), 0.0)
        if cmd is not None and cmd.frequency == 14.0 and cmd.amplitude > 0:
            kicks.add(cmd)
        t += 1e-3
    assert kicks == {Command(0.20, 14.0, 0.0, 4.9, 0.08)}   # the best entry within the continuous limit
    assert ctrl.boost_time_used == 0.0


def test_gives_up_after_give_up_time_and_backs_off():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping({"give_up_time": 2.0}), small_map())
    feed(ctrl, 0.0, 3.0, lambda t: min(0.02 * t, 0.008), info=follow)
    assert ctrl.phase == Phase.ABORTED
    assert "gave up" in ctrl.message
    t_abort = ctrl.events[0].t_engaged + 2.0
    assert ctrl.t_phase == pytest.approx(t_abort, abs=2e-3)
    assert ctrl.command == Command(0.15, 55.0)     # the map's robust backward point
    feed(ctrl, 3.0, t_abort + 1.1, lambda t: 0.008 - 0.01 * (t - 3.0), info=follow)
    assert ctrl.command.amplitude == 0.0           # after back_off_time: nothing driven


def test_fixed_cruise_never_engages():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping({"fixed_cruise": True}), small_map())
    feed(ctrl, 0.0, 3.0, lambda t: min(0.02 * t, 0.008), info=follow)
    assert ctrl.phase == Phase.CRUISE and ctrl.command == Command(0.15, 50.0)


def test_stale_stream_stops_commanding_and_resumes_on_new_state():
    ctrl = FoldCrossingController(ControllerConfig.from_mapping(), small_map())
    feed(ctrl, 0.0, 0.5, lambda t: 0.02 * t, info=follow)
    ctrl.on_stale("no state")
    assert ctrl.command is None and ctrl.phase == Phase.STALE
    assert ctrl.status().message == "no state"
    ctrl.on_state(0.6, 0.012, 0.0)
    assert ctrl.phase == Phase.CRUISE and ctrl.command is not None


# --- closed loop: controller + simulated coil driver + model ---------------------------------
@pytest.fixture(scope="module")
def repo_map() -> CrossingMap:
    return CrossingMap.load(MAP_FILE)


def test_closed_loop_crosses_case2_and_continues(repo_map):
    from capsule_analysis.closed_loop import run

    r = run(repo_map, 8.0, fold="case2", until_past=0.03)
    (tc,) = r.crossing_times()
    assert tc is not None and tc < 3.0   # model-time budget (measured: 1.45 s, the first kick)
    assert r.x_c[-1] > r.fold_far_ends[0]
    assert r.events and r.events[0].t_cleared is not None and r.events[0].attempts == 1
    assert r.x_c.min() > -0.005   # no kick threw it back (unsynchronised kicks did, to -50 mm)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_loop_crosses_a_fold_train_with_late_commands(repo_map, seed):
    """Three mixed folds 32 mm apart (their contact windows leave 8 mm of flat between them);
    commands miss the next chunk boundary at random, as over ROS in real time."""
    from capsule_analysis.closed_loop import run

    folds = ["case2@0.01266", "case5@0.045", "case3@0.077"]
    r = run(repo_map, 12.0, fold=None, folds=folds, until_past=0.04, late=0.3, seed=seed)
    times = r.crossing_times()
    assert all(t is not None for t in times) and times[-1] < 6.0   # measured: 2.7-3.2 s
    assert r.x_c[-1] > r.fold_far_ends[-1] + 0.04
    # every stall the controller engaged it got past, at the first kick. Measured: a kick can
    # carry the capsule over the next fold too; it can also leave it trapped for a while just
    # past a fold's far end, where the cruise oscillates without progress: a stall like a fold's
    assert 2 <= len(r.events) <= 4 and all(e.t_cleared is not None and e.attempts == 1 for e in r.events)


def test_fixed_cruise_alone_is_stopped_by_the_fold(repo_map):
    from capsule_analysis.closed_loop import run

    r = run(repo_map, 4.0, fold="case2", controller={"fixed_cruise": True})
    assert r.crossing_times() == [None]
    assert r.x_c.max() < r.fold_far_ends[0] - 0.015     # never even on top of the fold


MU, E_SUBSTRATE = 0.2293, 10e3   # Table 1


@pytest.mark.parametrize("variant", [
    {"capsule.mu": MU * 0.8}, {"capsule.mu": MU * 1.2},
    {"capsule.E": E_SUBSTRATE * 0.8, "fold_stiffness_scale": 0.8},
    {"capsule.E": E_SUBSTRATE * 1.2, "fold_stiffness_scale": 1.2}],
    ids=["mu x0.8", "mu x1.2", "tissue x0.8", "tissue x1.2"])
def test_closed_loop_crosses_every_case_with_friction_or_tissue_off_by_20_percent(repo_map, variant):
    """The map was computed at Table 1's mu and tissue moduli; here the capsule meets a world
    20 % off (tissue: substrate E and the fold's modulus, the Table-2 fold refitted)."""
    from capsule_analysis.closed_loop import run

    for k, case in enumerate(("case2", "case3", "case4", "case5")):
        r = run(repo_map, 8.0, fold=case, sim=variant, until_past=0.01, late=0.3, seed=k)
        (tc,) = r.crossing_times()
        assert tc is not None and tc < 8.0, (case, r.messages)   # measured: 1.4-4.2 s
        assert r.x_c[-1] > r.fold_far_ends[0]
