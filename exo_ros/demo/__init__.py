"""``exo-demo``: the main job end to end — session, tune, session again, compare.

What it does (LLE by default, ``--robot rax1`` for the RAX-1 abduction exercise):

1. **Session "before"**: the bundled graph (``lle_gait`` / ``rax1_abduction``: plant_sim,
   one ``pid_<joint>`` per joint, trajectory) in lockstep with the papers' gains (LLE:
   ABBO, ``001_…`` Table 8; RAX-1: ABC-PID IAE, ``000_…`` Tables 6–7; the bundled gains
   YAML), plus the recorder writing ``<run>/before``. Ziegler-Nichols is not used: on the LLE
   its gains fall outside the PID's allowed range, and RAX-1's linearised joints have no
   P-control stability boundary (``docs/tuning.md``).
2. **Tuning**: a graph of plant_sim (waiting at step 0), the PID nodes (papers' gains) and
   the ``tuner`` node, whose settings are given as node parameters (algorithm, population,
   iterations, objective IAE on the session's reference and horizon). The demo calls
   ``/tuner/tune``, prints ``/tuner/progress``; the tuner checks the gains (stable, Ms,
   better) and pushes them to the PID nodes. The demo reads them back from every PID node
   (``GetParameters``) and checks they are the tuner's.
3. **Session "after"**: the same graph as 1, the PID nodes loading the tuner's
   ``gains.yaml`` (the pushed gains) over the papers' gains; the recorder writes
   ``<run>/after``.
4. The before/after table per joint (RMSE, IAE, ME, overshoot) from the two bags, computed by
   exo-bag's code (:mod:`exo_ros.bag.analysis`), and a report with plots
   (:mod:`exo_ros.bag.report`) in ``<run>/report/``.

How a session is restarted: every session is a fresh graph (new plant_sim at rest, new PID
nodes at rest, new trajectory, new recorder). The PID nodes have no reset service and keep
their integrator and filter state, so re-using the pushed-to nodes would start the second
session from the end state of another run; a fresh graph starts exactly where the tuner's
objective starts (the plant's initial state, the reference from t = 0, controllers at rest),
so the measured cost equals the tuner's prediction. Both sessions are started the same way:
plant_sim, trajectory and the recorder first (the lockstep plant waits at step 0 and
re-sends it), the PID nodes released only once the recorder subscribes to ``/joint_states``
and ``/exo/reference``, so both bags hold every state and reference from t = 0.

Processes: every graph is run by :class:`exo_ros.process_group.GraphRunner` (own process group per
node, parent-death signal, SIGINT → SIGTERM → SIGKILL). Nodes released later are started by
the runner through :mod:`exo_ros.demo_gate`, which imports the node and runs it when the demo
creates a file.
Numba kernels: before the first session the demo loads the nodes' kernels once itself
(:func:`exo_ros.demo_gate.warm_node_kernels`), so that the nodes load them from the on-disk
cache instead of five processes compiling the same kernels at once on the first run in a
clone; the tuner's kernels are warmed by a background process during the first
session (``python -m exo_ros.demo_gate --warm-tuner``), waited for before the tuning. On a
warm cache both take a few seconds.
Node logs go to ``<run>/demo.log``. Ctrl-C stops the graph in progress and exits 130; a
failure stops it and exits 1; nothing is left running.

The package, one job per module:

* :mod:`exo_ros.demo.plan`: the robots' setups, the :class:`Plan` resolved from the command
  line, the environment, the command lines of the session and tuning graphs (no ROS);
* :mod:`exo_ros.demo.client`: the demo's own rclpy node (diagnostics, progress, service calls);
* :mod:`exo_ros.demo.session`: running one graph while a worker drives it (the session and
  tuning workers, the push check, the tuner's kernel warm-up);
* :mod:`exo_ros.demo.report`: the before/after table and ``report.md`` (no ROS);
* :mod:`exo_ros.demo.cli`: ``exo-demo``'s parser and the four steps.
"""

from exo_ros.demo.cli import build_parser, main, run
from exo_ros.demo.plan import ROBOTS, Plan, RobotSetup, make_plan, session_commands, tune_commands
from exo_ros.demo.report import comparison_rows, table_text, table_value
from exo_ros.graph_config import CONFIG_DIR

__all__ = [
    "CONFIG_DIR",
    "ROBOTS",
    "Plan",
    "RobotSetup",
    "build_parser",
    "comparison_rows",
    "main",
    "make_plan",
    "run",
    "session_commands",
    "table_text",
    "table_value",
    "tune_commands",
]
