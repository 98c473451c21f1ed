"""The simulator model: definition, kinematics, inverse/direct kinematics, workspace check.

The 9-DoF simulator (hexapod on a tripod) loaded from ``protocols/simulators/`` (Table 2.2),
its rotations (eq. 2.1-2.8), the cues at the CRP (eq. 2.9-2.17), the actuator space (eq.
2.28-2.36) and the limits check. May import ``mca_runtime.motion``, ``exceptions`` and
``protocols``.
"""
