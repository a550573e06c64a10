"""``urhrc.sim``: the simulated UR10 ("real" robot), labelled contact scenarios, batched rollouts
(MJX or MuJoCo C) and the paper's Section 4 measurement experiments.

>>> plant = urhrc.sim.Plant(urhrc.ur10(), truth=urhrc.sim.paper_truth())
>>> scen = urhrc.sim.scenarios(jax.random.key(0), n=4096, duration=10.0)
>>> traces = urhrc.sim.rollout(plant, scen, controller=None, dt=0.002)
>>> data = urhrc.sim.experiment("static_poses", plant, n_poses=500, payload=4.002)
"""
from .truth import PAPER_FRICTION, Sensors, Truth, paper_truth
from .plant import Labels, Plant, TrueState
from .scenarios import Load, Scenario, load_at, quiet, reference, scenarios
from .csim import CSim, Controller, tracking_controller
from .rollout import Traces, rollout
from .experiments import EXPERIMENTS, experiment

__all__ = ["Plant", "paper_truth", "Truth", "Sensors", "PAPER_FRICTION", "scenarios", "Scenario", "Load",
           "load_at", "reference", "quiet", "rollout", "CSim", "Controller", "Traces", "tracking_controller",
           "Labels", "TrueState", "experiment", "EXPERIMENTS"]
