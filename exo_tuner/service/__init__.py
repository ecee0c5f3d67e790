"""The tuning pipeline of the ``tuner`` node, without ROS: one module per job.

The node (:mod:`exo_ros.nodes.tuner`) only moves values between ROS and these functions:

1. :mod:`~exo_tuner.service.settings`: :func:`settings_from_params` validates the node's
   parameters into :class:`TunerSettings` (:data:`SETTINGS`: defaults, descriptions, ranges).
2. :mod:`~exo_tuner.service.problem`: :func:`plant_info_from_params` turns the parameters
   read from the running ``plant_sim`` (robot, rate, initial state, controlled joints) into
   :class:`PlantInfo`; :func:`check_joints` checks the joints to tune against it;
   :func:`build_problem` makes one :class:`exo_tuner.problems.TuningProblem` per joint on
   that model and rate.
3. :mod:`~exo_tuner.service.evaluate`: :func:`evaluate_gains` (costs, step metrics, the
   linearised loop's stability and Ms) and :func:`constrained_objective` (the checks as the
   search's hard constraint).
4. :mod:`~exo_tuner.service.run`: :func:`run_tuning` runs :func:`exo_tuner.minimise` per
   joint (in this process or on a Dask cluster) with a progress and cancel callback, and
   evaluates the new gains and the gains in use on the same objective.
5. :mod:`~exo_tuner.service.checks`: :func:`pre_push_checks` decides whether the gains may be
   pushed (stable on the linearised loop, ``Ms <= ms_max``, better than the gains in use).
6. :mod:`~exo_tuner.service.push`: :func:`push_all_or_nothing` pushes with a caller-supplied
   setter and restores the nodes already changed if one rejects or does not answer.
7. :mod:`~exo_tuner.service.summary`: :func:`build_summary` / :func:`save_results` give the
   JSON summary and the params YAML.
8. :mod:`~exo_tuner.service.decide`: :func:`conclude_run` takes the decision after a run
   (cancelled, checks failed, tuned, pushed, push failed) over the node's setter.
9. :mod:`~exo_tuner.service.warm`: :func:`warm_up` compiles what the first call runs.

No ROS import (``tests/test_layering.py`` checks it). See ``docs/tuning-service.md``.
"""

from exo_tuner.service.checks import Check, failed_checks, pre_push_checks
from exo_tuner.service.decide import SUCCESS_STATUSES, conclude_run
from exo_tuner.service.evaluate import constrained_objective, evaluate_gains
from exo_tuner.service.problem import (
    PID_CONFIG_PARAMS,
    PLANT_PARAMS,
    PROBLEM_MODEL,
    TUNER_RATE_HZ_MIN,
    ZERO_GAINS,
    PlantInfo,
    build_problem,
    check_joints,
    design_vector,
    gains_dict,
    gains_from_params,
    gains_needed,
    gains_to_params,
    pid_configs_for,
    plant_info_from_params,
    problem_joints,
)
from exo_tuner.service.push import (
    PushReport,
    PushTarget,
    Setter,
    push_all_or_nothing,
    push_targets,
)
from exo_tuner.service.run import (
    JointResult,
    ProgressFn,
    TuningOutcome,
    run_searches_remote,
    run_tuning,
    search_joint,
)
from exo_tuner.service.settings import (
    SETTINGS,
    SettingSpec,
    TunerSettings,
    check_setting,
    settings_from_params,
)
from exo_tuner.service.summary import build_summary, jsonable, save_results
from exo_tuner.service.warm import WARM_ROBOTS, bundled_config_dir, warm_gains, warm_up

__all__ = [
    "PID_CONFIG_PARAMS",
    "PLANT_PARAMS",
    "PROBLEM_MODEL",
    "SETTINGS",
    "TUNER_RATE_HZ_MIN",
    "WARM_ROBOTS",
    "ZERO_GAINS",
    "Check",
    "JointResult",
    "PlantInfo",
    "ProgressFn",
    "PushReport",
    "PushTarget",
    "SUCCESS_STATUSES",
    "SettingSpec",
    "Setter",
    "TunerSettings",
    "TuningOutcome",
    "build_problem",
    "build_summary",
    "conclude_run",
    "gains_needed",
    "push_targets",
    "bundled_config_dir",
    "check_joints",
    "check_setting",
    "constrained_objective",
    "design_vector",
    "evaluate_gains",
    "failed_checks",
    "gains_dict",
    "gains_from_params",
    "gains_to_params",
    "jsonable",
    "pid_configs_for",
    "plant_info_from_params",
    "pre_push_checks",
    "problem_joints",
    "push_all_or_nothing",
    "run_searches_remote",
    "run_tuning",
    "save_results",
    "search_joint",
    "settings_from_params",
    "warm_gains",
    "warm_up",
]
