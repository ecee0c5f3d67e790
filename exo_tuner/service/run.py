"""One tuning run: the per-joint searches (in this process or on a Dask cluster), then the
evaluation of the final gain set and of the gains in use.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any
from uuid import uuid4

import numpy as np

from exo_sim.errors import ConfigError
from exo_tuner.api import minimise
from exo_tuner.service.evaluate import constrained_objective, evaluate_gains
from exo_tuner.service.problem import (
    ZERO_GAINS,
    PlantInfo,
    build_problem,
    design_vector,
    pid_configs_for,
    problem_joints,
)
from exo_tuner.service.settings import TunerSettings


@dataclass
class JointResult:
    """Outcome of one joint: tuned gains, optimiser result, metrics new and in use."""

    joint: str
    gains: np.ndarray | None
    gains_in_use: np.ndarray
    x: np.ndarray | None = None
    nfev: int = 0
    nit: int = 0
    wall_time: float = 0.0
    message: str = ""
    success: bool = False
    metrics: dict[str, Any] = field(default_factory=dict)
    metrics_in_use: dict[str, Any] = field(default_factory=dict)


@dataclass
class TuningOutcome:
    """Outcome of :func:`run_tuning`."""

    joints: dict[str, JointResult]
    cancelled: bool
    wall_time: float
    problems: dict[str, dict] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def nfev(self) -> int:
        """Evaluations over every joint."""
        return sum(r.nfev for r in self.joints.values())

    def new_gain_set(self, in_use: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Gains in use with the tuned joints replaced by their new gains."""
        out = {k: np.asarray(v, dtype=float) for k, v in in_use.items()}
        for j, r in self.joints.items():
            if r.gains is not None:
                out[j] = r.gains
        return out


ProgressFn = Callable[[dict[str, Any]], None]


def search_joint(
    settings: TunerSettings,
    info: PlantInfo,
    joint: str,
    current: Mapping[str, np.ndarray],
    tuned_before: Sequence[str],
    callback: Callable | None = None,
) -> tuple[Any, dict]:
    """The search of one joint: its problem held at ``current``, the hard constraint of
    :func:`constrained_objective` over ``tuned_before`` and ``joint``; returns
    ``(OptimiseResult with gains, problem description)``. A plain function of its
    arguments, so that it runs the same in this process or on a Dask worker."""
    prob = build_problem(settings, info, joint, current)
    desc = prob.describe()
    constrained = constrained_objective(prob, settings.ms_max, [*tuned_before, joint])
    prob.ms_max = None  # the constraint is in `constrained`
    res = minimise(
        constrained,
        prob.bounds,
        settings.algorithm,
        iterations=settings.iterations,
        population=settings.population,
        seed=settings.seed,
        callback=callback,
    )
    res.gains = prob.gains(res.x)
    return res, desc


def _search_after(
    settings: TunerSettings,
    info: PlantInfo,
    joint: str,
    gains_in_use: Mapping[str, np.ndarray],
    before: list,
) -> tuple[Any, dict]:
    """:func:`search_joint` after the joints of the same plant tuned before it (``before``:
    their ``(joint, (result, description))``, Dask futures resolved by the scheduler)."""
    current = {k: np.asarray(v, dtype=float) for k, v in gains_in_use.items()}
    tuned = []
    for j, (res, _desc) in before:
        if res.success:
            current[j] = np.asarray(res.gains, dtype=float)
            tuned.append(j)
    return search_joint(settings, info, joint, current, tuned)


def run_tuning(
    settings: TunerSettings,
    info: PlantInfo,
    joints: Sequence[str],
    gains_in_use: Mapping[str, np.ndarray],
    *,
    on_progress: ProgressFn | None = None,
    should_stop: Callable[[], bool] | None = None,
    pid_params: Mapping[str, Mapping[str, Any]] | None = None,
) -> TuningOutcome:
    """Tune ``joints`` one after the other, then evaluate the final gain set.

    Each joint's problem holds the other joints at the gains in use, or at the new gains of a
    joint tuned before it. The search's hard constraint is :func:`constrained_objective`
    (stable, ``Ms <= ms_max`` for this joint and the joints of its plant tuned before it),
    so that the final gain set passes the same checks before the push. ``on_progress``
    receives a dict after every iteration (``joint``, ``joint_index``, ``n_joints``,
    ``iteration``, ``iterations``, ``best_cost``, ``evaluations`` (this run, all joints),
    ``elapsed`` (s since the start)).
    ``should_stop`` is polled after every iteration; ``True`` stops the run (``cancelled``).
    ``pid_params``: ``{joint: {u_min, u_max, anti_windup, tt}}`` read from the PID nodes; the
    final evaluation simulates those limits (see :func:`pid_configs_for`).

    With ``settings.scheduler`` set, the searches run on that Dask cluster instead
    (:func:`run_searches_remote`: the same results; progress once per joint and every
    second); the final evaluation stays here.
    """
    t0 = time.monotonic()
    current = {k: np.asarray(v, dtype=float) for k, v in gains_in_use.items()}
    results: dict[str, JointResult] = {}
    problems: dict[str, dict] = {}
    done_nfev = 0
    cancelled = False
    stop = should_stop or (lambda: False)
    remote = None
    if settings.scheduler and not stop():
        remote = run_searches_remote(
            settings, info, joints, gains_in_use, on_progress=on_progress, should_stop=stop, t0=t0
        )
        cancelled = remote is None
    for ji, joint in enumerate(joints):
        if cancelled or stop():
            cancelled = True
            break

        def callback(it, _joint=joint, _ji=ji, _base=done_nfev) -> bool:
            if on_progress is not None:
                on_progress(
                    dict(
                        state="running",
                        joint=_joint,
                        joint_index=_ji,
                        n_joints=len(joints),
                        iteration=int(it.iteration),
                        iterations=settings.iterations,
                        best_cost=float(it.cost),
                        evaluations=int(_base + it.nfev),
                        elapsed=time.monotonic() - t0,
                    )
                )
            return bool(stop())

        tuned_before = [j for j in joints[:ji] if results.get(j) and results[j].gains is not None]
        if remote is not None:
            res, problems[joint] = remote[joint]
        else:
            res, problems[joint] = search_joint(
                settings, info, joint, current, tuned_before, callback
            )
        done_nfev += int(res.nfev)
        jr = JointResult(
            joint=joint,
            gains=None,
            gains_in_use=current[joint].copy(),
            nfev=int(res.nfev),
            nit=int(res.nit),
            wall_time=float(res.wall_time),
            message=str(res.message),
            success=bool(res.success),
        )
        results[joint] = jr
        if res.message == "stopped by the callback" and stop():
            cancelled = True
            break
        if res.success:
            jr.x = np.asarray(res.x, dtype=float)
            jr.gains = np.asarray(res.gains, dtype=float)
            current[joint] = jr.gains
    warnings: list[str] = []
    if not cancelled:
        for joint, jr in results.items():
            prob = build_problem(settings, info, joint, current)
            names = prob.plant.joint_names
            new = prob.hold_gains.copy()
            old = np.array(
                [
                    gains_in_use.get(j, ZERO_GAINS) if j in info.controlled else ZERO_GAINS
                    for j in names
                ],
                dtype=float,
            )
            cfgs, warn = pid_configs_for(prob, pid_params)
            warnings += [w for w in warn if w not in warnings]
            if jr.gains is not None:
                jr.metrics = evaluate_gains(prob, new, cfgs, jr.x)
            jr.metrics_in_use = evaluate_gains(
                prob, old, cfgs, design_vector(prob, jr.gains_in_use)
            )
    return TuningOutcome(
        joints=results,
        cancelled=cancelled,
        wall_time=time.monotonic() - t0,
        problems=problems,
        warnings=warnings,
    )


def run_searches_remote(
    settings: TunerSettings,
    info: PlantInfo,
    joints: Sequence[str],
    gains_in_use: Mapping[str, np.ndarray],
    *,
    on_progress: ProgressFn | None = None,
    should_stop: Callable[[], bool] | None = None,
    t0: float | None = None,
    poll_s: float = 1.0,
) -> dict[str, tuple[Any, dict]] | None:
    """Run the search of every joint on the Dask cluster of ``settings.scheduler``.

    A joint's search depends on the joints of the same plant before it (their new gains are
    held, and its constraint checks them), so those form a chain of Dask tasks; joints of
    different plants (the LLE's two legs) run side by side. Each search is
    :func:`search_joint` with the same arguments as in-process, so the gains are the same.
    ``on_progress`` gets a message when a joint finishes and every ``poll_s`` seconds;
    ``should_stop`` is polled as often and cancels the searches not finished (returns None).

    Raises
    ------
    ConfigError
        ``scheduler`` unreachable (within ``service_timeout``), or a search failed on the
        cluster (its error).
    """
    from exo_tuner.sweep import DaskExecutor

    stop = should_stop or (lambda: False)
    t0 = time.monotonic() if t0 is None else t0
    ex = DaskExecutor(
        scheduler=settings.scheduler, dashboard=False, timeout=max(settings.service_timeout, 5.0)
    )
    try:
        try:
            ex.start()
        except (OSError, TimeoutError) as exc:
            raise ConfigError(
                "scheduler",
                f"= {settings.scheduler!r}: no Dask scheduler with workers answers ({exc})",
            ) from exc
        client = ex.client
        futures: dict[str, Any] = {}
        for joint in joints:
            plant = problem_joints(info.robot, joint)
            before = [(j, futures[j]) for j in joints[: joints.index(joint)] if j in plant]
            futures[joint] = client.submit(
                _search_after,
                settings,
                info,
                joint,
                dict(gains_in_use),
                before,
                pure=False,
                key=f"exo-tuner-{joint}-{uuid4().hex[:8]}",
            )
        out: dict[str, tuple[Any, dict]] = {}
        while len(out) < len(futures):
            if stop():
                for f in futures.values():
                    f.cancel()
                return None
            for ji, (joint, f) in enumerate(futures.items()):
                if joint in out or not f.done():
                    continue
                try:
                    out[joint] = f.result()
                except Exception as exc:  # reported as the call's error
                    raise ConfigError(
                        "scheduler",
                        f"= {settings.scheduler!r}: the search of "
                        f"{joint} failed on the cluster: "
                        f"{type(exc).__name__}: {exc}",
                    ) from exc
                res = out[joint][0]
                if on_progress is not None:
                    on_progress(
                        dict(
                            state="running",
                            joint=joint,
                            joint_index=ji,
                            n_joints=len(joints),
                            iteration=int(res.nit),
                            iterations=settings.iterations,
                            best_cost=float(res.cost),
                            evaluations=sum(int(r.nfev) for r, _ in out.values()),
                            elapsed=time.monotonic() - t0,
                            scheduler=settings.scheduler,
                        )
                    )
            if len(out) < len(futures):
                if on_progress is not None:
                    on_progress(
                        dict(
                            state="running",
                            joints_done=len(out),
                            n_joints=len(joints),
                            iterations=settings.iterations,
                            elapsed=time.monotonic() - t0,
                            scheduler=settings.scheduler,
                        )
                    )
                _wait_any([f for j, f in futures.items() if j not in out], poll_s)
        return out
    finally:
        ex.close()


def _wait_any(futures: list, timeout: float) -> None:
    from distributed import wait

    try:
        wait(futures, timeout=timeout, return_when="FIRST_COMPLETED")
    except TimeoutError:
        pass
