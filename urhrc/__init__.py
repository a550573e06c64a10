"""urhrc: model-based physical human-robot collaboration for Universal Robots arms, in JAX."""
from . import _interrupt
if _interrupt.is_command():      # the urhrc command: Ctrl-C exits 130 cleanly from here on (before JAX loads)
    _interrupt.install()
# Everything is loaded on first use (PEP 562 module __getattr__): ``import urhrc`` stays cheap and
# loads neither jax nor mujoco, scipy or optax; ``urhrc.ur10()`` loads the model layer, and so on.
_EXPORTS = {
    ".model.robot": "Friction Payload Robot RobotDescriptionError validate",
    ".model.catalog": "ur10 ur10e",
    ".model.kinematics": "frame_poses flange_pose sensor_pose jacobian linear_jacobian point_jacobian "
                         "point_position",
    ".model.dynamics": "mass_matrix gravity coriolis_matrix coriolis_transpose_qd coriolis_qd mass_matrix_dot "
                       "kinetic_energy friction_current friction_torque inverse_dynamics motor_torque "
                       "motor_currents forward_dynamics dynamics_terms link_params",
    ".model.regressors": "regressor regressor_batch extended_regressor extended_params base_parameters "
                         "BaseParameters",
    ".model.urdf": "from_urdf example_robot_data_urdf",
    ".model.gravity_paper": "gravity_coefficients gravity_regressor extended_gravity_regressor "
                            "extended_gravity_coefficients",
    ".model.effects": "Effect EffectType make:make_effect register:register_effect",
    ".diagnose": "diagnose add_effect before_after hidden_effect_case",
    ".model.store": "save_model load_model resolve_model",
    ".hrc": "Measurement residual_observer admittance contact_detector ft_calibration hrc_step HRCParams "
            "HRCState HRCStep REASONS",
    ".runtime": "Loop export_step load_step save_step",
    ".identify": "save_robot load_robot",
}
_SUBPACKAGES = ("model", "io", "hrc", "sim", "identify", "diagnose", "tune", "runtime")

__version__ = "0.1.0"

_WHERE = {}
for _mod, _names in _EXPORTS.items():
    for _item in _names.split():
        _attr, _, _alias = _item.partition(":")
        _WHERE[_alias or _attr] = (_mod, _attr)
del _mod, _names, _item, _attr, _alias

__all__ = sorted(_WHERE) + list(_SUBPACKAGES)


def __getattr__(name):
    import importlib
    if name in _WHERE:
        mod, attr = _WHERE[name]
        value = getattr(importlib.import_module(mod, __name__), attr)
    elif name in _SUBPACKAGES:
        value = importlib.import_module("." + name, __name__)
    else:
        raise AttributeError(f"module 'urhrc' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


def _keep_functions():
    """``urhrc.diagnose`` is the function, as before, even after ``import urhrc.diagnose.compare``
    (the import system sets the subpackage as an attribute of its parent)."""
    import sys
    import types

    class _Package(types.ModuleType):
        def __setattr__(self, name, value):
            if isinstance(value, types.ModuleType) and _WHERE.get(name, ("",))[0] == "." + name:
                value = getattr(value, _WHERE[name][1])
            super().__setattr__(name, value)
    sys.modules[__name__].__class__ = _Package


_keep_functions()
