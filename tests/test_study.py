"""Tests of roboctrl.study: sweeps, Monte-Carlo perturbations, Dask execution, plots, CLI."""

from __future__ import annotations

import itertools
import os
import pathlib
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest
from scipy import optimize, stats

from roboctrl import simulate
from roboctrl.control import PDGravityCompensation
from roboctrl.errors import ParameterError, SimulationError
from roboctrl.models import Planar2R
from roboctrl.scenario import ScenarioError
from roboctrl.study import (
    kp_convergence_region,
    lognormal,
    normal,
    prepare,
    relative,
    sweep,
    uniform,
)
from roboctrl.study.distributions import from_spec
from roboctrl.study.plots import ecdf
from roboctrl.trajectory import Constant

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
Q_D = np.array([0.5, 0.5])


@pytest.fixture
def robot():
    return Planar2R()


@pytest.fixture
def law(robot):
    return PDGravityCompensation(robot, Kp=100.0, Kd=20.0, q_d=Q_D)


def _fast(**kw):
    return {"t_final": 2.0, "q0": [0.0, 0.0], "dt": 5e-3, **kw}


# -- distributions ----------------------------------------------------------------------------
def test_quantiles_match_scipy():
    u = np.array([1e-6, 0.1, 0.5, 0.77, 1 - 1e-6])
    np.testing.assert_allclose(normal(2.0, 0.3).ppf(u), stats.norm(2.0, 0.3).ppf(u), rtol=1e-12)
    np.testing.assert_allclose(normal(2.0, variance=0.09).ppf(u), stats.norm(2.0, 0.3).ppf(u),
                               rtol=1e-12)
    a, b = (1.8 - 2.0) / 0.3, (2.5 - 2.0) / 0.3
    np.testing.assert_allclose(normal(2.0, 0.3, low=1.8, high=2.5).ppf(u),
                               stats.truncnorm(a, b, loc=2.0, scale=0.3).ppf(u), rtol=1e-9)
    np.testing.assert_allclose(lognormal(1.5, 0.2).ppf(u), stats.lognorm(0.2, scale=1.5).ppf(u),
                               rtol=1e-12)
    np.testing.assert_allclose(uniform(-1.0, 3.0).ppf(u), stats.uniform(-1.0, 4.0).ppf(u))
    np.testing.assert_allclose(relative(0.1).ppf(u, base=2.0),
                               2.0 * stats.uniform(0.9, 0.2).ppf(u))
    np.testing.assert_allclose(relative(0.1, "normal").ppf(u[1:4], base=2.0),
                               2.0 * stats.norm(1.0, 0.1).ppf(u[1:4]), rtol=1e-9)


def test_sample_moments():
    rng = np.random.default_rng(3)
    x = normal(1.0, 0.2).sample(rng, 200_000)
    assert abs(x.mean() - 1.0) < 3e-3 and abs(x.std() - 0.2) < 3e-3
    y = relative(0.3).sample(rng, 200_000, base=4.0)
    assert y.min() >= 4.0 * 0.7 and y.max() <= 4.0 * 1.3
    assert abs(y.std() - 4.0 * 0.3 / np.sqrt(3)) < 1e-2


@pytest.mark.parametrize("make, match", [
    (lambda: normal(1.0, -0.1), "normal: expected a non-negative std"),
    (lambda: normal(1.0, variance=-1.0), "normal: expected a non-negative variance"),
    (lambda: normal(1.0), "exactly one of std and variance"),
    (lambda: uniform(2.0, 1.0), "uniform: expected low ≤ high"),
    (lambda: lognormal(-1.0, 0.1), "lognormal: expected a positive median"),
    (lambda: relative(-0.1), "relative: expected a non-negative fraction"),
    (lambda: from_spec("sweep.perturbations.m2", {"dist": "gauss"}), r"m2\.dist: expected one"),
    (lambda: from_spec("p.m2", {"dist": "normal", "mean": 1, "variance": -2}),
     r"p\.m2: normal: expected a non-negative variance, got variance = -2"),
])
def test_distribution_errors(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


# -- samples ------------------------------------------------------------------------------------
def test_grid_is_the_cartesian_product(robot, law):
    kp1, kd = [50.0, 80.0, 120.0], [10.0, 30.0]
    res = sweep(robot, law, gains={"Kp1": kp1, "Kd": kd}, metrics=["final_error"], **_fast())
    assert list(zip(res.frame["Kp1"], res.frame["Kd"])) == list(itertools.product(kp1, kd))
    assert res.frame["sample"].tolist() == list(range(6))


def test_draws_do_not_depend_on_chunking_and_are_common_across_grid(robot, law):
    kw = dict(gains={"Kp": [60.0, 150.0]}, perturbations={"m2": relative(0.3), "l1": uniform(
        0.9, 1.1)}, samples=5, seed=11, metrics=["final_error", "peak_torque"], **_fast())
    a = sweep(robot, law, chunk_size=3, **kw).frame
    b = sweep(robot, law, chunk_size=100, **kw).frame
    pd.testing.assert_frame_equal(a, b)
    # the same draw r perturbs the robot identically at both grid points
    g0, g1 = a[a.grid == 0], a[a.grid == 1]
    np.testing.assert_array_equal(g0["m2"].to_numpy(), g1["m2"].to_numpy())
    assert g0["m2"].nunique() == 5
    c = sweep(robot, law, chunk_size=3, **{**kw, "seed": 12}).frame
    assert not np.allclose(a["m2"], c["m2"])


def test_perturbations_hit_the_true_robot_only(robot, law):
    """The law keeps its nominal g(q_d): the loop settles where K_P(q_d - q) + ĝ(q_d) = g(q)."""
    Kp = np.diag([60.0, 40.0])
    fq = {"q1_final": lambda r: r.q[-1, :, 0], "q2_final": lambda r: r.q[-1, :, 1]}
    res = sweep(robot, law, gains={"Kp": [Kp]}, perturbations={"m2": [1.4], "dc1": [0.4]},
                metrics={"final_error": None, **fq}, t_final=12.0, q0=[0.0, 0.0], dt=5e-3)
    row = res.frame.iloc[0]
    true = Planar2R(m=(1.0, 1.4), dc=(0.4, 0.5))
    g_nom = robot.gravity(Q_D)
    q_eq = optimize.fsolve(lambda q: Kp @ (Q_D - q) + g_nom - true.gravity(q), Q_D, xtol=1e-13)
    np.testing.assert_allclose([row.q1_final, row.q2_final], q_eq, atol=1e-6)
    assert row.final_error > 1e-2  # a real residual error from the model mismatch


def test_metrics_against_a_direct_computation(robot, law):
    kp = [30.0, 90.0, 400.0]
    res = sweep(robot, law, gains={"Kp": kp}, t_final=3.0, q0=[0.0, 0.0], dt=2e-3,
                settle_rel=0.05, backend="numpy").frame
    for k, row in zip(kp, res.itertuples()):
        one = simulate(robot, PDGravityCompensation(robot, Kp=k, Kd=20.0, q_d=Q_D), 3.0,
                       [0.0, 0.0], dt=2e-3, backend="numpy")
        en = np.linalg.norm(Q_D - one.q, axis=-1)
        thr = 0.05 * en[0]
        settle = next(one.t[i] for i in range(len(en)) if np.all(en[i:] <= thr))
        assert row.final_error == pytest.approx(en[-1], rel=1e-12)
        assert row.rms_error == pytest.approx(np.sqrt(np.sum((en[1:] ** 2 + en[:-1] ** 2) / 2
                                                             * np.diff(one.t)) / 3.0), rel=1e-9)
        assert row.settling_time == pytest.approx(settle)
        assert row.peak_torque == pytest.approx(np.abs(one.tau).max(), rel=1e-12)
        assert row.converged == (en[-1] <= 1e-3) and not row.diverged


def test_unsettled_runs_have_nan_settling_time(robot, law):
    res = sweep(robot, law, gains={"Kp": [100.0]}, t_final=0.2, q0=[0.0, 0.0], dt=5e-3).frame
    assert np.isnan(res.settling_time[0]) and not res.converged[0]


def test_batched_equals_member_by_member(robot, law):
    kw = dict(gains={"Kp1": [40.0, 90.0], "Kp2": [30.0, 70.0, 200.0]}, **_fast())
    a = sweep(robot, law, chunk_size=64, **kw).frame
    b = sweep(robot, law, chunk_size=1, **kw).frame
    pd.testing.assert_frame_equal(a, b)


# -- divergence -------------------------------------------------------------------------------
class PositionFeedback:
    """u = -K_D q̇ + c q (test law): unstable for c > 0, a stable spring for c < 0."""

    state_size = 0

    def __init__(self, c):
        self.c = np.asarray(c, float)
        self.batch_shape = self.c.shape
        self.reference = Constant([0.0, 0.0])

    def initial_state(self):
        return np.zeros(self.batch_shape + (0,))

    def torque(self, t, q, dq, z):
        return -5.0 * np.asarray(dq) + self.c[..., None] * np.asarray(q)

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.broadcast_shapes(np.shape(q)[:-1], self.batch_shape) + (0,))


def test_diverging_members_are_isolated_with_their_time():
    robot = Planar2R(g0=0.0)
    cs = [-40.0, 60.0, -20.0, 30.0, -60.0]
    res = sweep(robot, PositionFeedback, gains={"c": cs}, t_final=4.0, q0=[0.3, 0.2], dt=5e-3,
                state_bound=100.0).frame
    assert res.diverged.tolist() == [c > 0 for c in cs]
    for c, row in zip(cs, res.itertuples()):
        if c > 0:
            with pytest.raises(SimulationError) as err:
                simulate(robot, PositionFeedback(c), 4.0, [0.3, 0.2], dt=5e-3, state_bound=100.0)
            assert row.t_diverged == err.value.time and np.isnan(row.final_error)
            assert not row.converged
        else:
            one = simulate(robot, PositionFeedback(c), 4.0, [0.3, 0.2], dt=5e-3)
            assert row.final_error == pytest.approx(one.final_error(), rel=1e-12)
            assert np.isnan(row.t_diverged)


# -- bad specifications: clear errors before anything runs -------------------------------------
@pytest.fixture
def no_simulation(monkeypatch):
    import roboctrl

    def boom(*a, **k):
        raise AssertionError("simulate must not run for a bad specification")

    monkeypatch.setattr(roboctrl, "simulate", boom)


@pytest.mark.parametrize("kw, err, match", [
    (dict(gains={"Kp1": []}), ParameterError, r"gains\.Kp1: empty grid"),
    (dict(perturbations={"mass": relative(0.1)}, samples=3), ParameterError,
     r"perturbations\.mass: unknown parameter 'mass' of Planar2R; expected one of .*'m2'"),
    (dict(perturbations={"m3": [1.0]}), ParameterError, r"m3: m has elements 1…2, got index 3"),
    (dict(gains={"Kx": [1.0]}), ParameterError, r"gains\.Kx: unknown argument 'Kx'"),
    (dict(perturbations={"m2": relative(0.1)}), ParameterError, r"samples: expected the number"),
    (dict(gains={"Kp": [10.0]}, samples=4), ParameterError, r"samples: 4 draws but nothing"),
    (dict(perturbations={"m2": relative(1.5)}, samples=2), ParameterError,
     r"perturbations\.m2: the distribution relative.* gives -0\.49.*m: expected positive"),
    (dict(perturbations={"l1": normal(1.0, 0.3)}, samples=2), ParameterError,
     r"perturbations\.l1: the distribution normal.*rejected: l: expected positive"),
    (dict(gains={"Kp1": [50.0, -1.0]}), ValueError,
     r"gains\.Kp1: the grid gives -1\.0, which is rejected: Kp: expected a symmetric positive"),
    (dict(gains={"Kp": [10.0]}, metrics=["overshoot"]), ParameterError,
     r"metrics: unknown metric 'overshoot'"),
])
def test_bad_specifications(robot, law, no_simulation, kw, err, match):
    with pytest.raises(err, match=match):
        sweep(robot, law, **{**_fast(), **kw})


def test_prepare_counts_samples(robot, law):
    spec = prepare(robot, law, gains={"Kp1": [1.0, 2.0, 3.0]}, perturbations={
        "m2": relative(0.1)}, samples=4, chunk_size=5, **_fast())
    assert spec.n_samples == 12 and spec.n_chunks == 3


# -- the worked example: λ_min(K_P) > α is sufficient, not necessary -----------------------------
def test_kp_region_sufficient_not_necessary():
    robot = Planar2R()
    q_d = np.array([np.pi / 4, 0.0])
    grid = [2.0, 9.0, 16.0, 23.0, 30.0, 60.0]
    finals = {"q1_f": lambda r: r.q[-1, :, 0], "q2_f": lambda r: r.q[-1, :, 1],
              "dq_f": lambda r: np.linalg.norm(r.dq[-1], axis=-1)}
    reg = kp_convergence_region(robot, grid, grid, extra_metrics=finals)
    from roboctrl.analysis import gravity_gradient_bound

    assert reg.alpha == pytest.approx(gravity_gradient_bound(robot).alpha, rel=1e-6)
    df = reg.frame
    lam = np.minimum(df.Kp1, df.Kp2)  # λ_min of diag(k1, k2)
    above = lam > reg.alpha
    assert above.sum() == 9 and df.converged[above].all()  # the sufficient condition
    below = ~above
    assert df.converged[below].any() and not df.converged[below].all()  # not necessary
    # necessary (linearisation at q_d, ∂g/∂q by central differences of g): where
    # K_P + ∂g/∂q(q_d) has a negative eigenvalue q_d is unstable and no loop converges
    h = 1e-6
    dg = np.stack([(robot.gravity(q_d + h * e) - robot.gravity(q_d - h * e)) / (2 * h)
                   for e in np.eye(2)], -1)
    local = np.array([np.linalg.eigvalsh(np.diag([a, b]) + dg)[0]
                      for a, b in zip(df.Kp1, df.Kp2)])
    assert (local < 0).sum() >= 6 and not df.converged[local < 0].any()
    # a loop that did not converge and is at rest sits at another equilibrium of the
    # closed loop, K_P(q_d - q) + g(q_d) = g(q), which exists only where λ_min(K_P) ≤ α
    stuck = df[~df.converged & (df.dq_f < 1e-4)]
    assert len(stuck) >= 6 and (np.minimum(stuck.Kp1, stuck.Kp2) <= reg.alpha).all()
    for row in stuck.itertuples():
        q = np.array([row.q1_f, row.q2_f])
        res = np.diag([row.Kp1, row.Kp2]) @ (q_d - q) + robot.gravity(q_d) - robot.gravity(q)
        assert np.linalg.norm(res) < 1e-3 and np.linalg.norm(q - q_d) > 0.1
    c = reg.counts()
    assert c["above"] == c["above_converged"] == 9 and 0 < c["below_converged"] < c["below"]
    fig = reg.plot()
    ax = fig.axes[0]
    assert ax.get_legend().get_texts()[0].get_text().startswith("λ_min(K_P) = α")
    mesh = ax.collections[0]
    table = df.pivot(index="Kp2", columns="Kp1", values="converged").to_numpy(float)
    np.testing.assert_array_equal(np.asarray(mesh.get_array()).reshape(table.shape), table)


# -- results, plots --------------------------------------------------------------------------------
def test_xarray_and_distribution_plot(robot, law):
    res = sweep(robot, law, gains={"Kp": [60.0, 150.0]}, perturbations={"m2": relative(0.2)},
                samples=6, **_fast())
    ds = res.to_xarray()
    assert dict(ds.sizes) == {"Kp": 2, "draw": 6}
    np.testing.assert_array_equal(ds["final_error"].sel(Kp=150.0).values,
                                  res.frame.final_error[res.frame.Kp == 150.0].to_numpy())
    fig = res.distribution("final_error", by="Kp", log=True)
    assert len(fig.axes) == 2 and "diverged 0 (0.0 %)" in fig._suptitle.get_text()
    from roboctrl.plot import new_figure

    own, axes = new_figure(2, 1)  # on the caller's axes: nothing added, no suptitle
    assert res.distribution("final_error", ax=axes[:, 0]) is own
    assert len(own.axes) == 2 and own._suptitle is None
    assert "diverged 0 (0.0 %)" in axes[0, 0].get_title()
    np.testing.assert_allclose(axes[1, 0].lines[0].get_xdata(),
                               np.sort(res.frame.final_error.to_numpy()))
    x, F = ecdf([0.3, np.nan, 0.1, 0.2])
    np.testing.assert_allclose(x, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(F, [1 / 3, 2 / 3, 1.0])
    s = res.summary()
    assert s["samples"] == 12 and s["diverged_fraction"] == 0.0


@pytest.mark.slow  # a fresh process
def test_study_plots_never_import_pyplot():
    """In a fresh interpreter (python-control, imported by other tests, loads pyplot)."""
    import subprocess

    code = ("import sys\n"
            "from roboctrl.models import Planar2R\n"
            "from roboctrl.control import PDGravityCompensation\n"
            "from roboctrl.study import sweep, relative\n"
            "r = Planar2R()\n"
            "law = PDGravityCompensation(r, 100.0, 20.0, [0.5, 0.5])\n"
            "res = sweep(r, law, gains={'Kp1': [60.0, 150.0], 'Kp2': [60.0, 150.0]},\n"
            "            perturbations={'m2': relative(0.2)}, samples=2, t_final=0.2,\n"
            "            q0=[0.0, 0.0], dt=0.01, progress=False)\n"
            "res.heatmap('final_error', 'Kp1', 'Kp2'); res.distribution('final_error')\n"
            "assert 'matplotlib.pyplot' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_heatmap_means_over_draws(robot, law):
    res = sweep(robot, law, gains={"Kp1": [40.0, 90.0], "Kp2": [30.0, 70.0, 200.0]},
                perturbations={"m1": relative(0.2)}, samples=3, **_fast())
    fig = res.heatmap("final_error")
    got = np.asarray(fig.axes[0].collections[0].get_array()).reshape(3, 2)
    want = np.array([[res.frame.final_error[(res.frame.Kp1 == a) & (res.frame.Kp2 == b)].mean()
                      for a in (40.0, 90.0)] for b in (30.0, 70.0, 200.0)])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    with pytest.raises(ParameterError, match="'m1' is not a scalar grid variable"):
        res.heatmap("final_error", "Kp1", "m1")


# -- Dask: identical results, a killed worker loses nothing ---------------------------------------
def _mc_kw(**extra):
    return dict(gains={"Kp1": [60.0, 150.0]}, perturbations={"m2": relative(0.3),
                "I1": lognormal(1 / 12, 0.2)}, samples=4, seed=5, chunk_size=3, **_fast(), **extra)


def test_dask_in_process_identical_to_local(robot, law):
    distributed = pytest.importorskip("distributed")
    local = sweep(robot, law, **_mc_kw()).frame
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            res = sweep(robot, law, client=client, **_mc_kw())
        by_address = sweep(robot, law, client=cluster.scheduler_address, **_mc_kw())
    assert res.executor == "dask"
    pd.testing.assert_frame_equal(res.frame, local)
    pd.testing.assert_frame_equal(by_address.frame, local)


@pytest.mark.slow  # a process pool whose worker is killed and replaced (7 s)
def test_killed_worker_still_returns_every_sample(robot, law):
    distributed = pytest.importorskip("distributed")

    def slow(result):  # a local function: shipped to the workers by value
        time.sleep(0.4)
        return np.zeros(result.batch_shape).ravel()

    kw = _mc_kw(metrics={"final_error": None, "slow": slow})
    kw["samples"], kw["chunk_size"] = 6, 1  # 12 chunks of ≥ 0.4 s on 2 workers
    local = sweep(robot, law, **{**kw, "metrics": ["final_error"]}).frame
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            client.run(lambda: __import__("roboctrl.study.engine"))  # warm the workers
            pids = client.run(os.getpid)
            victim = sorted(pids)[0]
            killed = {}
            stop = threading.Event()

            def kill():  # until the sweep ends (a cold, loaded machine may need > 20 s)
                deadline = time.time() + 300
                while not stop.is_set() and time.time() < deadline:
                    done = client.run_on_scheduler(
                        lambda dask_scheduler: sum(ts.state == "memory" or ts.state ==
                                                   "released" for ts in
                                                   dask_scheduler.tasks.values()))
                    processing = client.processing().get(victim, ())
                    if done >= 1 and processing:
                        killed["tasks"] = processing
                        os.kill(pids[victim], 9)
                        killed["at"] = time.time()
                        return
                    time.sleep(0.05)

            t = threading.Thread(target=kill)
            t.start()
            res = sweep(robot, law, client=client, **kw)
            end = time.time()
            stop.set()
            t.join()
    # the kill landed while the victim was running chunks, before the sweep ended
    assert "at" in killed and killed["tasks"] and killed["at"] < end
    assert len(res.frame) == 12
    pd.testing.assert_frame_equal(res.frame.drop(columns="slow"), local)


@pytest.mark.slow  # a pool of spawned processes
def test_local_process_pool_identical(robot, law):
    local = sweep(robot, law, **_mc_kw()).frame

    def peak_q1(result):  # a local function: must travel by value to the processes
        return np.abs(result.q[..., 0]).max(axis=0).ravel()

    pooled = sweep(robot, law, workers=2, **_mc_kw(metrics={**{m: None for m in (
        "final_error", "rms_error", "settling_time", "peak_torque", "converged")},
        "peak_q1": peak_q1}))
    assert pooled.executor == "local-processes"
    pd.testing.assert_frame_equal(pooled.frame.drop(columns="peak_q1"), local)
    with pytest.raises(ParameterError, match="workers: expected a positive integer"):
        sweep(robot, law, workers=0, **_mc_kw())


# -- command line ----------------------------------------------------------------------------------
def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


BASE = """
[robot]
model = "2r"
[law]
type = "PDGravityCompensation"
Kp = 50.0
Kd = 8.0
q_d = [0.0, 0.0]
[simulation]
t_final = 2.0
q0 = [-1.0, 0.0]
dt = 0.005
"""


def test_cli_sweep_file(tmp_path, capsys):
    from roboctrl.cli.main import main

    text = EXAMPLES.joinpath("sweep_pd_gravity_compensation.toml").read_text()
    text = text.split("[sweep.gains]")[0] + "[sweep.gains]\nKp1 = [5.0, 40.0]\nKp2 = [5.0, 40.0]\n"
    path = _write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 0
    df = pd.read_csv(out / "samples.csv")
    assert len(df) == 4 and {"Kp1", "Kp2", "final_error", "diverged"} <= set(df.columns)
    assert (out / "heatmap.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "alpha: 21.1051" in printed and "samples: 4" in printed
    mc = _write(tmp_path, BASE + """
[sweep]
samples = 5
[sweep.gains]
Kp = [50.0, 100.0]
[sweep.perturbations]
m2 = {dist = "relative", fraction = 0.2}
""", "mc.toml")
    assert main(["sweep", str(mc), "--out", str(tmp_path / "mc")]) == 0
    assert len(pd.read_csv(tmp_path / "mc" / "samples.csv")) == 10
    assert (tmp_path / "mc" / "distribution.png").exists()


@pytest.mark.parametrize("tail, match", [
    ("[sweep.gains]\nKp1 = []\n", r"sweep\.gains\.Kp1: empty grid"),
    ("[sweep]\nsamples = 3\n[sweep.perturbations]\nm2 = {dist = \"normal\", mean = 1.0, "
     "variance = -0.1}\n", r"sweep\.perturbations\.m2: normal: expected a non-negative variance"),
    ("[sweep]\nsamples = 3\n[sweep.perturbations]\nmass = {dist = \"relative\", fraction = "
     "0.1}\n", r"sweep\.perturbations\.mass: unknown parameter 'mass'"),
    ("[sweep]\nsample = 3\n", r"sweep\.sample: unknown key"),
    ("[sweep.gains]\nKp1 = \"big\"\n", r"sweep\.gains\.Kp1: expected a list of values"),
    ("", r"sweep: missing section \[sweep\]"),
])
def test_cli_bad_specs(tmp_path, no_simulation, capsys, tail, match):
    from roboctrl.cli.main import main
    from roboctrl.scenario import load_sweep

    path = _write(tmp_path, BASE + tail)
    with pytest.raises(ScenarioError, match=match):
        load_sweep(path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "error: sweep" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_import_roboctrl_does_not_load_dask():
    code = ("import sys, roboctrl, roboctrl.study\n"
            "from roboctrl.study import engine, distributions, plots\n"
            "print(any(m.split('.')[0] in ('dask', 'distributed') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
