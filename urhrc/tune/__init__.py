"""``urhrc.tune``: metrics on labelled rollouts, optax tuning of the HRC gains, sweeps, the regression gate."""
from .gains import (GainsError, PAPER, load_gains, save_gains, validate_gains, paper_gains, to_params, from_params,
                    robot_id)
from .metrics import compute as compute_metrics, from_traces as metrics_from_traces, table as metrics_table
from .objective import GainScenario, Problem, problem, closed_loop, replay_data, replay_sums
from .optimize import tune
from .evaluate import Metrics, Rows, evaluator, rows_from_recordings, stack_gains
from . import evaluate  # the module: urhrc.tune.evaluate.evaluate (exact, P x R); closed loop: optimize.evaluate
from .sweep import parse_grid, run_sweep, pareto
from .regress import regress, make_baseline
from .sharding import batch_mesh, shard_batch, initialize

