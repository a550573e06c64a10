"""urhrc: model-based physical human-robot collaboration for Universal Robots arms, in JAX.

The public face, one flat table: each name below is ``module.attribute``, loaded on first use
(PEP 562 ``__getattr__``), so that ``import urhrc`` loads neither jax nor mujoco, scipy or optax
(``tests/test_import.py``; measured on the shared 2-core machine at load 19: ``import urhrc``
0.04 s, resolving every name of this table 27.5 s). The subpackages (``urhrc.model``, ``urhrc.hrc``, ``urhrc.io``,
``urhrc.sim``, ``urhrc.identify``, ``urhrc.diagnose``, ``urhrc.detect``, ``urhrc.tune``,
``urhrc.runtime``, ``urhrc.report``) are modules as usual; ``urhrc.diagnose`` is the package and
its function is ``urhrc.diagnose.diagnose``, here ``urhrc.diagnose_model``. Layers:
docs/ARCHITECTURE.md.
"""
import importlib

from . import _interrupt

if _interrupt.is_command():      # the urhrc command: Ctrl-C exits 130 cleanly from here on (before JAX loads)
    _interrupt.install()

__version__ = "0.1.0"

#: name -> (module, attribute)
_PUBLIC = {
    "Friction":                       (".model.robot", "Friction"),
    "Payload":                        (".model.robot", "Payload"),
    "Robot":                          (".model.robot", "Robot"),
    "RobotDescriptionError":          (".model.robot", "RobotDescriptionError"),
    "validate":                       (".model.robot", "validate"),
    "ur10":                           (".model.catalog", "ur10"),
    "ur10e":                          (".model.catalog", "ur10e"),
    "frame_poses":                    (".model.kinematics", "frame_poses"),
    "flange_pose":                    (".model.kinematics", "flange_pose"),
    "sensor_pose":                    (".model.kinematics", "sensor_pose"),
    "jacobian":                       (".model.kinematics", "jacobian"),
    "linear_jacobian":                (".model.kinematics", "linear_jacobian"),
    "point_jacobian":                 (".model.kinematics", "point_jacobian"),
    "point_position":                 (".model.kinematics", "point_position"),
    "mass_matrix":                    (".model.dynamics", "mass_matrix"),
    "gravity":                        (".model.dynamics", "gravity"),
    "coriolis_matrix":                (".model.dynamics", "coriolis_matrix"),
    "coriolis_transpose_qd":          (".model.dynamics", "coriolis_transpose_qd"),
    "coriolis_qd":                    (".model.dynamics", "coriolis_qd"),
    "mass_matrix_dot":                (".model.dynamics", "mass_matrix_dot"),
    "kinetic_energy":                 (".model.dynamics", "kinetic_energy"),
    "friction_current":               (".model.dynamics", "friction_current"),
    "friction_torque":                (".model.dynamics", "friction_torque"),
    "inverse_dynamics":               (".model.dynamics", "inverse_dynamics"),
    "motor_torque":                   (".model.dynamics", "motor_torque"),
    "motor_currents":                 (".model.dynamics", "motor_currents"),
    "forward_dynamics":               (".model.dynamics", "forward_dynamics"),
    "dynamics_terms":                 (".model.dynamics", "dynamics_terms"),
    "link_params":                    (".model.dynamics", "link_params"),
    "regressor":                      (".model.regressors", "regressor"),
    "regressor_batch":                (".model.regressors", "regressor_batch"),
    "extended_regressor":             (".model.regressors", "extended_regressor"),
    "extended_params":                (".model.regressors", "extended_params"),
    "base_parameters":                (".model.regressors", "base_parameters"),
    "BaseParameters":                 (".model.regressors", "BaseParameters"),
    "from_urdf":                      (".model.urdf", "from_urdf"),
    "example_robot_data_urdf":        (".model.urdf", "example_robot_data_urdf"),
    "gravity_coefficients":           (".model.gravity_paper", "gravity_coefficients"),
    "gravity_regressor":              (".model.gravity_paper", "gravity_regressor"),
    "extended_gravity_regressor":     (".model.gravity_paper", "extended_gravity_regressor"),
    "extended_gravity_coefficients":  (".model.gravity_paper", "extended_gravity_coefficients"),
    "Effect":                         (".model.effects", "Effect"),
    "EffectType":                     (".model.effects", "EffectType"),
    "make_effect":                    (".model.effects", "make"),
    "register_effect":                (".model.effects", "register"),
    "save_model":                     (".model.store", "save_model"),
    "load_model":                     (".model.store", "load_model"),
    "resolve_model":                  (".model.store", "resolve_model"),
    "Measurement":                    (".hrc", "Measurement"),
    "residual_observer":              (".hrc", "residual_observer"),
    "admittance":                     (".hrc", "admittance"),
    "contact_detector":               (".hrc", "contact_detector"),
    "ft_calibration":                 (".hrc", "ft_calibration"),
    "hrc_step":                       (".hrc", "hrc_step"),
    "HRCParams":                      (".hrc", "HRCParams"),
    "HRCState":                       (".hrc", "HRCState"),
    "HRCStep":                        (".hrc", "HRCStep"),
    "REASONS":                        (".hrc", "REASONS"),
    "identify_model":                 (".identify", "identify_model"),
    "IdentifyOptions":                (".identify", "IdentifyOptions"),
    "IdentifyResult":                 (".identify", "IdentifyResult"),
    "load_robot":                     (".identify", "load_robot"),
    "save_robot":                     (".identify", "save_robot"),
    "diagnose_model":                 (".diagnose", "diagnose"),
    "add_effect":                     (".diagnose", "add_effect"),
    "before_after":                   (".diagnose", "before_after"),
    "hidden_effect_case":             (".diagnose", "hidden_effect_case"),
    "detect_recordings":              (".detect", "detect_recordings"),
    "DetectResult":                   (".detect", "DetectResult"),
    "Loop":                           (".runtime", "Loop"),
    "Summary":                        (".runtime", "Summary"),
    "TickResult":                     (".runtime", "TickResult"),
    "export_step":                    (".runtime", "export_step"),
    "load_step":                      (".runtime", "load_step"),
    "save_step":                      (".runtime", "save_step"),
}

_SUBPACKAGES = ("model", "io", "hrc", "sim", "identify", "diagnose", "detect", "tune", "runtime", "report")

__all__ = sorted(_PUBLIC) + list(_SUBPACKAGES)


def __getattr__(name):
    if name in _PUBLIC:
        mod, attr = _PUBLIC[name]
        value = getattr(importlib.import_module(mod, __name__), attr)
    elif name in _SUBPACKAGES:
        value = importlib.import_module("." + name, __name__)
    else:
        raise AttributeError(f"module 'urhrc' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
