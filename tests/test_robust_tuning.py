"""robust_tune: against an exhaustive search computed separately, reproducibility, executors, constraints.

The plant: a one-link arm with one flexible mode (truth and design), under sampled joint PD. The
reference computation never goes through the tuner's path (TruthPlants, its evaluator, its loop
matrix): each truth plant is ``coupled_model`` of the arm with the new stiffness (the CasADi
linearisation), discretised by ``control.c2d``, and the PD loop is closed by hand,
A_cl = Ad - Bd [kp kd] C_(theta, theta_dot).
"""

from __future__ import annotations

import concurrent.futures as cf

import control
import numpy as np
import pytest

from flexctrl.controllers.lqr import lqg, lqr_design
from flexctrl.errors import ParameterError
from flexctrl.maneuver import Maneuver
from flexctrl.models.linearize import coupled_model
from flexctrl.params import Arm, Link
from flexctrl.robustness.structures import LQGStructure, LQRStructure, PDStructure
from flexctrl.robustness.truth import with_joint_stiffness
from flexctrl.robustness.tuning import TuningConstraints, robust_tune

DT = 0.008  # coarse sampling: the PD's damping and stability depend strongly on the joint stiffness
RANGE = (20.0, 800.0)
BOUNDS = {"kp1": (0.5, 60.0), "kd1": (0.02, 6.0)}


def one_link():
    return Arm(links=(Link(length=0.5, flexural_rigidity=10.0, linear_density=1.0, joint_stiffness=200.0,
                           hub_inertia=0.01, damping_ratio=0.01),), gravity=0.0)


def pd_structure():
    return PDStructure(kp=8.0, kd=0.5, dt=DT, n_joints=1, bounds=BOUNDS)


_PLANTS = {}


def reference_plant(sigma):
    """(Ad, Bd, C_(theta, theta_dot)) by the CasADi linearisation and control.c2d (not TruthPlants)."""
    if sigma not in _PLANTS:
        m = coupled_model(with_joint_stiffness(one_link(), {0: sigma}), [0.0], n_modes=1)
        d = control.c2d(m.ss, DT, method="zoh")
        names = list(m.ss.output_labels)
        C = np.asarray(m.ss.C)[[names.index("theta1"), names.index("theta1_dot")]]
        _PLANTS[sigma] = (np.asarray(d.A), np.asarray(d.B), C)
    return _PLANTS[sigma]


def reference_worst_damping(kp, kd, sigmas):
    """min over sigmas and poles of -Re s / |s|, s = ln z / dt, for gain arrays kp, kd (any shape)."""
    kp, kd = np.broadcast_arrays(np.asarray(kp, float), np.asarray(kd, float))
    worst = np.full(kp.shape, np.inf)
    gains = np.stack([kp.ravel(), kd.ravel()], axis=-1)[:, None, :]  # (N, 1, 2)
    for s in sigmas:
        Ad, Bd, C = reference_plant(float(s))
        Acl = Ad[None] - (Bd[None] @ gains) @ C[None]
        z = np.linalg.eigvals(Acl)
        with np.errstate(divide="ignore"):
            sp = np.log(z.astype(complex)) / DT
        zeta = np.where(np.isfinite(sp), -sp.real / np.abs(sp), 1.0).min(axis=1)
        worst = np.minimum(worst, zeta.reshape(kp.shape))
    return worst


def small_run(**kw):
    opts = dict(joints=0, stiffness_range=RANGE, n_modes_truth=1, n_starts=2, max_evaluations=40, seed=3)
    opts.update(kw)
    return robust_tune(pd_structure(), one_link(), **opts)


def test_tuned_pd_beats_an_exhaustive_grid_search():
    res = robust_tune(pd_structure(), one_link(), joints=0, stiffness_range=RANGE, n_modes_truth=1, n_starts=3,
                      max_evaluations=120, seed=0)
    sigmas = np.geomspace(*RANGE, 41)
    kp = np.geomspace(*BOUNDS["kp1"], 40)
    kd = np.geomspace(*BOUNDS["kd1"], 40)
    grid = reference_worst_damping(kp[:, None], kd[None, :], sigmas)
    best = float(grid.max())
    tuned = float(reference_worst_damping(res.parameters["kp1"], res.parameters["kd1"], sigmas))
    nominal = float(reference_worst_damping(8.0, 0.5, sigmas))
    assert best > nominal + 0.05  # the search space has something to find
    assert tuned >= best - 1e-6
    # the tuner's own worst case is refined between grid points: never above the reference grid's value
    assert res.tuned.worst_case <= tuned + 1e-9
    assert res.tuned.worst_case == pytest.approx(tuned, abs=2e-3)
    assert RANGE[0] <= res.tuned.worst_stiffness[0] <= RANGE[1]
    assert res.nominal.worst_case == pytest.approx(nominal, abs=2e-3)
    # the certificate is the exact interval: stable inside by the reference computation, range contained
    assert res.certified and "certified stable" in res.summary()
    iv = res.certificate[0].interval
    for end in (iv.lower, iv.upper):
        if end is not None:
            assert reference_worst_damping(res.parameters["kp1"], res.parameters["kd1"], [end * 1.001 if end == iv.lower
                                                                                          else end / 1.001]) > 0
    assert all(h.worst_case <= 1 for h in res.history) and res.n_evaluations > 0


def test_uncertified_range_is_said_plainly():
    # the bundled two-link LQI, its weights pinned to the nominal design (span 1.0001): issue 14 reports
    # it unstable below 118.7 N m/rad on joint 1, so [50, 800] cannot be certified
    from arms import two_link_arm
    from flexctrl.models.lumping import LumpingPolicy

    arm = two_link_arm(damping_ratio=0.01)
    st = LQRStructure(arm=arm, configuration=(0.0, 0.0), n_modes=2, dt=0.002,
                      sensors=("theta1", "theta2", "joint_deflection1", "joint_deflection2"),
                      Q={"theta1": 400.0, "theta2": 400.0, "tip_deflection1": 1000.0, "tip_deflection2": 1000.0},
                      R=1.0, integral=True, integral_weight=100.0, span=1.0001,
                      lumping=LumpingPolicy(configuration=(0.0, 0.0)))
    res = robust_tune(st, arm, joints=0, stiffness_range=(50.0, 800.0), n_modes_truth=3, n_starts=1,
                      max_evaluations=10, lumping=LumpingPolicy(configuration=(0.0, 0.0)))
    assert not res.certified
    assert res.certificate[0].interval.lower == pytest.approx(118.7, abs=0.05)
    assert res.tuned.worst_case < 0 and res.tuned.worst_stiffness[0] < 118.7
    assert "NOT certified over the requested [50, 800]" in res.summary()


def test_seeded_reproducibility():
    a, b = small_run(), small_run()
    assert a.parameters == b.parameters
    assert [(h.start, h.iteration, h.objective) for h in a.history] == [(h.start, h.iteration, h.objective)
                                                                        for h in b.history]
    c = small_run(seed=4)
    assert [h.parameters for h in c.history if h.start == 1] != [h.parameters for h in a.history if h.start == 1]


def test_thread_pool_equals_serial():
    serial = small_run()
    with cf.ThreadPoolExecutor(2) as pool:
        threaded = small_run(executor=pool)
    assert threaded.parameters == serial.parameters
    assert [h.objective for h in threaded.history] == [h.objective for h in serial.history]


@pytest.mark.slow
def test_dask_executor_equals_serial():
    distributed = pytest.importorskip("distributed")
    serial = small_run()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        remote = small_run(executor=client.get_executor())
    assert remote.parameters == serial.parameters
    assert [h.objective for h in remote.history] == [h.objective for h in serial.history]


def test_constraints_hold_or_are_reported():
    m = Maneuver(start=(0.0,), goal=(0.5,), duration=0.5)
    ok = small_run(constraints=TuningConstraints(min_disk_margin=0.5, max_settling_time=3.0, maneuver=m))
    assert ok.tuned.feasible and ok.tuned.min_disk_margin >= 0.5 and ok.tuned.settling_time <= 3.0
    impossible = small_run(constraints=TuningConstraints(min_disk_margin=1.99))
    assert not impossible.tuned.feasible
    assert "NOT met" in impossible.summary()


def test_bad_inputs_are_refused():
    with pytest.raises(ParameterError, match="stiffness_range"):
        small_run(stiffness_range=(300.0, 800.0))  # does not contain the nominal 200
    with pytest.raises(ParameterError, match="objective"):
        small_run(objective="speed")
    with pytest.raises(ParameterError, match="max_settling_time needs maneuver"):
        TuningConstraints(max_settling_time=1.0)
    with pytest.raises(ParameterError, match="bounds"):
        PDStructure(kp=8.0, kd=0.5, dt=DT, n_joints=1, bounds={"kp2": (1.0, 2.0)})
    with pytest.raises(ParameterError, match="executor"):
        small_run(executor=object())


def test_lq_structures_build_the_named_designs():
    arm = one_link()
    kw = dict(arm=arm, configuration=(0.0,), n_modes=1, dt=0.002, sensors=("theta1", "joint_deflection1"),
              Q={"theta1": 100.0, "tip_deflection1": 10.0}, R=1.0, integral=True, integral_weight=10.0)
    lqi = LQRStructure(**kw)
    assert lqi.names == ("Q.theta1", "Q.tip_deflection1", "integral_weight1")
    p = np.array([200.0, 5.0, 30.0])
    c = lqi.build(p)
    m = coupled_model(arm, [0.0], n_modes=1)
    ref = lqg(lqr_design(m, {"theta1": 200.0, "tip_deflection1": 5.0}, 1.0, dt=0.002, integral=True,
                         integral_weight=30.0), sensors=("theta1", "joint_deflection1"))
    for k in ("Ac", "Bc", "Cc", "Dc"):
        np.testing.assert_allclose(getattr(c, k), getattr(ref, k), rtol=1e-12, atol=1e-12)
    g = LQGStructure(**kw, process_noise=1e-2, measurement_noise=(1e-6, 1e-8))
    assert g.names[-3:] == ("process_noise1", "measurement_noise.theta1", "measurement_noise.joint_deflection1")
    cg = g.build(np.concatenate([p, [1e-1, 1e-5, 1e-7]]))
    refg = lqg(lqr_design(m, {"theta1": 200.0, "tip_deflection1": 5.0}, 1.0, dt=0.002, integral=True,
                          integral_weight=30.0), sensors=("theta1", "joint_deflection1"), process_noise=1e-1,
               measurement_noise=[1e-5, 1e-7])
    np.testing.assert_allclose(cg.Ac, refg.Ac, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g.lower, g.initial / 100.0)
