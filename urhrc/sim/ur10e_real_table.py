"""The parameter table of :func:`urhrc.sim.truth.ur10e_real_truth`: what the real UR10e showed.

Identified once on ``../shared/data/ur10e-real`` (the recordings are not in the repository) with

    urhrc identify identification/ur-20_02_19_14harm50sec.csv jointwise/ur-20_01_22-joint_*.csv \\
        --payload identification/ur-20_02_19_14harm50secLoad.csv --payload-mass 2.805 \\
        --robot ur10e --memory-friction auto --out m_real/

(full identification, LM converged after 74 iterations; memory friction kept on joints 2, 3, 5, 6;
6.6 min on 2 shared cores, 2026-12-15). ``drive_gain``, ``friction`` (eq. (23), current units),
``armature`` and ``memory_friction`` (joint numbered from 1: fh [A], delta [rad], alpha [s/rad])
are that model's. Joint 1's identified rotor inertia is negative (-0.537 kg m^2: joint 1 barely
accelerates against gravity-free inertia in these runs, the value is not physical); the table holds
:data:`urhrc.sim.truth.ROTOR_ARMATURE`'s 1.2 kg m^2 for it.

Noise (``noise``) measured on the static validation poses ``validation/ur-20_01_17-p1..p7.csv``
(100 Hz, robot at rest; first and last second dropped): per file and joint the standard deviation
of the signal high-passed at 5 Hz (4th-order Butterworth, zero phase), divided by sqrt(1 - 5/50)
for the white-noise band it removes; the table holds the median over the seven files (range
current: 0.040-0.046 A on joint 1 ... 0.0116-0.0125 A on joint 6). The currents are quantised at
1e-4 A. The controller's joint velocity is exactly 0 at rest (``qd_std`` 0; the truth floors it at
1e-5 rad/s). There is no F/T sensor on these logs: the truth keeps :meth:`Sensors.ur10`'s F/T noise.
Script: ``examples/ur10e_noise.py``.

``spread``: relative standard deviations (``drive_gain`` .. ``delta``; ``nu`` absolute [rad/s];
``mass`` relative and ``com`` [m] half-widths of a uniform draw) of the truth around the table at
``spread = 1``: about the identification's own scatter between runs (gains a few %, friction
10-20 %, memory friction 25-30 %).
"""

UR10E_REAL = {
    "source": "urhrc identify on ../shared/data/ur10e-real (14-harmonic pair + jointwise), --memory-friction auto",
    "drive_gain": [9.62261, 11.4634, 9.11148, 9.89101, 8.19075, 8.32515],
    "friction": {"a": [1.93466, 1.42759, 1.15637, 0.290104, 0.20753, 0.271679], "b": [-1.37062, -1.531, -0.529042, -0.275255, -0.312196, -0.232567], "S": [2.73109, 3.00693, 1.10589, 0.561748, 0.614278, 0.472008], "alpha": [115.152, 71.4579, 273.871, 84.6529, 128.434, 183.675], "nu": [0.00516264, 0.00616151, 0.00070345, 0.00549298, 0.00436739, 0.00243244]},
    "armature": [1.2, 1.46112, 0.327857, 0.252801, 0.277016, 0.282666],
    "memory_friction": {"2": {"fh": 0.530872, "delta": 0.000349736, "alpha": 100.0}, "3": {"fh": 0.206712, "delta": 0.000611575, "alpha": 273.871}, "5": {"fh": 0.246954, "delta": 0.00106945, "alpha": 100.0}, "6": {"fh": 0.134399, "delta": 0.000611575, "alpha": 183.675}},
    "noise": {"current_std": [0.0472328, 0.0409715, 0.0237993, 0.014265, 0.0133648, 0.0130897], "current_lsb": 1e-4,
              "q_std": [4.74342e-05, 2.319e-05, 1.47573e-05, 3.47851e-05, 3.3731e-05, 2.63523e-05], "qd_std": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]},
    "spread": {"drive_gain": 0.03, "a": 0.15, "b": 0.15, "S": 0.15, "alpha": 0.2, "nu": 0.002,
               "mass": 0.05, "com": 0.01, "armature": 0.2, "fh": 0.25, "delta": 0.3},
}

#: the model-error processes of ``ur10e_real_truth(matched=True)`` (:class:`urhrc.sim.errors.ModelErrors`,
#: ``params``) and the residual statistics they were fitted to (``real``: the real UR10e, ``base``: the same
#: trajectories replayed in the matched truth without its processes), per regime of
#: :func:`urhrc.sim.match.regimes` and joint 1-6: ``n`` samples, ``std`` about each run's mean [N m],
#: ``inc`` / ``inc2`` RMS change over 0.2 / 1 s [N m], ``inv_len`` mean 1 / run length [1/s]; ``levels``: RMS of the mean residual of each rest run >= 1 s.
#: Residual: ``urhrc detect``'s r with ur10e_rest (G = 25), model data/models/ur10e_full; data: the last 14 s
#: of p1-p7, the six jointwise runs and the 15-harmonic run (never push_pose_1). Written by
#: ``PYTHONPATH=$PWD python examples/fit_ur10e_errors.py`` (2026-12-22 16:10 UTC, 25 s; refitted after the replay's
#: tracker lost its gain on the measured position, ``urhrc.sim.match.replay`` ``kp = 0``). The
#: release's parameters are not fitted (no push in these recordings): they are the ranges ``urhrc tune
#: --real`` plants (:func:`urhrc.sim.match.fit`).
UR10E_ERRORS = {
    "real": {
        "rest": {"n": 8374, "std": [0.8047, 0.7125, 0.1792, 0.1872, 0.1472, 0.1338], "inc": [0.5077, 0.5353, 0.1269, 0.08782, 0.06457, 0.06812], "inc2": [1.108, 0.4667, 0.1546, 0.1734, 0.1394, 0.1981], "speed": [2.985e-07, 3.176e-06, 1.911e-07, 4.777e-08, 9.434e-07, 6.449e-07], "inv_len": 0.1672},
        "settle": {"n": 565, "std": [0.9821, 1.408, 0.6284, 0.1489, 0.1613, 0.1063], "inc": [1.224, 1.556, 0.6867, 0.1691, 0.1534, 0.1352], "inc2": [float("nan"), float("nan"), float("nan"), float("nan"), float("nan"), float("nan")], "speed": [5.965e-05, 0.000411, 0.0003658, 3.788e-05, 7.257e-06, 1.451e-05], "inv_len": 1.062},
        "slow": {"n": 42, "std": [1.66, 9.079, 2.168, 0.3956, 0.5816, 0.4238], "inc": [2.587, 12.66, 2.946, 0.5743, 1.047, 0.711], "inc2": [float("nan"), float("nan"), float("nan"), float("nan"), float("nan"), float("nan")], "speed": [0.01697, 0.05293, 0.009814, 0.0434, 0.01246, 0.02345], "inv_len": 2.381},
        "moving": {"n": 5457, "std": [2.554, 2.661, 1.428, 0.4737, 0.4221, 0.2025], "inc": [1.65, 2.023, 1.128, 0.4223, 0.271, 0.1145], "inc2": [3.724, 3.583, 2.176, 0.6889, 0.5128, 0.2602], "speed": [0.187, 0.1597, 0.1692, 0.1695, 0.104, 0.05024], "inv_len": 0.2932},
        "levels": {"n": 14, "std": [3.996, 3.632, 1.332, 0.6416, 1.111, 0.6124]},
    },
    "base": {
        "rest": {"n": 8228, "std": [0.1896, 0.1807, 0.08762, 0.05488, 0.03902, 0.03375], "inc": [0.2734, 0.258, 0.1264, 0.07783, 0.05523, 0.04806], "inc2": [0.2692, 0.2515, 0.1243, 0.07823, 0.0556, 0.04851], "speed": [5.488e-05, 4.471e-05, 2.452e-05, 4.939e-05, 4.155e-05, 4.718e-05], "inv_len": 0.1702},
        "settle": {"n": 565, "std": [0.6242, 0.1696, 0.1994, 0.05267, 0.03632, 0.03519], "inc": [0.8742, 0.2487, 0.2832, 0.07329, 0.04907, 0.04878], "inc2": [float("nan"), float("nan"), float("nan"), float("nan"), float("nan"), float("nan")], "speed": [0.0002072, 0.0002156, 0.0001435, 0.0001805, 0.000127, 4.313e-05], "inv_len": 1.062},
        "slow": {"n": 45, "std": [1.03, 0.4408, 0.3683, 0.07566, 0.03965, 0.1646], "inc": [1.854, 0.8293, 0.6407, 0.1054, 0.05046, 0.2918], "inc2": [float("nan"), float("nan"), float("nan"), float("nan"), float("nan"), float("nan")], "speed": [0.01576, 0.04818, 0.008715, 0.04048, 0.01153, 0.02186], "inv_len": 2.222},
        "moving": {"n": 5512, "std": [1.349, 2.829, 1.738, 0.4363, 0.124, 0.1062], "inc": [1.338, 0.7531, 0.5555, 0.1503, 0.09372, 0.0649], "inc2": [1.875, 3.033, 2.113, 0.5356, 0.1921, 0.1334], "speed": [0.197, 0.1681, 0.1786, 0.1789, 0.1095, 0.05256], "inv_len": 0.2903},
        "levels": {"n": 14, "std": [0.7705, 6.191, 3.854, 1.191, 0.0943, 0.1548]},
    },
    "params": {
        "rest_std": [1.528, 0.3317, 0.03877, 0.1453, 0.1195, 0.1724],
        "rest_tau": [5, 0.01, 5, 5, 5, 5],
        "settle_std": [1.528, 1.397, 0.5959, 0.1453, 0.1572, 0.1724],
        "settle_time": [1, 1, 1, 1, 1, 1],
        "move_std0": [1.088, 1.348, 0.6938, 0.3064, 0.4239, 0.3367],
        "move_std1": [12.61, 0, 0, 0, 0, 0],
        "move_tau": [5, 0.05712, 0.01, 0.113, 1.009, 5],
        "hold_std": [3.921, 0, 0, 0, 1.107, 0.5925],
        "hold_tau": [5, 0.01, 5, 5, 5, 5],
        "release_on": [2, 2, 2, 2, 2, 2],
        "release_offset": [0.25, 0.25, 0.25, 0.25, 0.25, 0.25],
        "release_tau": [0.85, 0.85, 0.85, 0.85, 0.85, 0.85],
        "rebound_max": [0.3, 0.3, 0.3, 0.3, 0.3, 0.3],
        "rebound_tau": [0.19, 0.19, 0.19, 0.19, 0.19, 0.19],
    },
}
UR10E_REAL["errors"] = UR10E_ERRORS["params"]
