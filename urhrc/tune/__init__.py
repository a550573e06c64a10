"""``urhrc.tune``: metrics on labelled rollouts, optax tuning of the HRC gains, sweeps, the regression gate."""
from .gains import (GainsError, PAPER, load_gains, save_gains, validate_gains, paper_gains, to_params, from_params,
                    robot_hash)
from .metrics import compute as compute_metrics, from_traces as metrics_from_traces, table as metrics_table
from .objective import GainScenario, Problem, problem, closed_loop, replay_data, replay_sums
from .optimize import tune, evaluate
from .sweep import parse_grid, run_sweep, pareto
from .regress import regress, make_baseline
from .sharding import batch_mesh, shard_batch, initialize
from .workflow import TuneOptions, TuneResult, tune_gains

