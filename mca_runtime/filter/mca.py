"""MCA_FILT: the filter-based MCA for the redundant 9-DoF simulator (thesis ch. 3, Fig. 3.8).

Signal flow of one 10 ms step (:meth:`FilterMca.step`):

1. **Scaling** (ch. 3.1): ``a = [k_x f_x, k_y f_y, k_z (f_z - g)]`` from the vehicle's
   specific force at the driver's head and ``r = [k_φ ω_x, k_θ ω_y, k_ψ ω_z]`` from its
   angular velocity. The vehicle's body rates stand in for its Cardan-angle rates (its roll
   and pitch stay within a few degrees, so they differ by less than 0.5 %).
2. **Frequency divider** (ch. 3.2, 3.7, eq. 3.1-3.2), for x and y: a complementary
   first-order pair at ``divider.tilt_*`` splits ``a`` into ``low`` and ``rest = a - low``;
   a second pair at ``divider.hexapod_*`` splits ``rest`` into ``band`` and
   ``high = rest - band``. So ``low + band + high = a`` exactly. The yaw rate is split the
   same way at ``divider.yaw`` into ``low`` (tripod) and ``high`` (hexapod).
3. **Tilt coordination** (ch. 3.3, eq. 3.9-3.10) of ``low`` with rate and acceleration
   limits (:mod:`mca_runtime.filter.tilt`), on the hexapod's φ and θ.
4. **Washout** (ch. 3.4, eq. 3.11-3.15) of every DoF channel to position, velocity and
   acceleration (:class:`~mca_runtime.filter.sections.PositionSection`): ``band`` → tripod x, y;
   ``high`` → hexapod x, y; ``a_z`` → first-order high-pass → hexapod z; roll and pitch
   rates → hexapod φ, θ (added to the tilt); yaw ``low`` → tripod ψ, ``high`` → hexapod ψ.
   The tripod moves in the inertial frame and the hexapod in the tripod frame, so ``band``
   is rotated into I by the commanded yaw ``ψ_IT + ψ_TH`` and ``high`` into T by
   ``ψ_TH`` (previous command) *before* the washout: the accelerations then act along the
   driver's axes, and the washout, linear in the frame it acts in, still returns every
   position to neutral.
5. **Pre-positioning** (ch. 3.6, optional): the washout's neutral point of the tripod x
   axis follows eq. 3.18 or 3.19-3.20, below the perception threshold
   (:mod:`mca_runtime.filter.prepositioning`).
6. **Workspace supervision** (ch. 3.7.1): the desired nine DoFs become the command within
   every DoF and actuator limit (:mod:`mca_runtime.filter.supervision`).

The command's position, velocity and acceleration are consistent in discrete time (the
samples of one trajectory with piecewise-constant acceleration, see
:mod:`mca_runtime.filter.sections`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from mca_runtime.exceptions import McaConfigError
from mca_runtime.filter.config import (
    DEFAULTS_FILE,
    FilterMcaConfig,
    Washout,
    load_filter_config,
)
from mca_runtime.filter.prepositioning import Prepositioning
from mca_runtime.filter.sections import PositionSection, Section, high_pass, low_pass
from mca_runtime.filter.supervision import WorkspaceSupervisor
from mca_runtime.filter.tilt import Tilt
from mca_runtime.mca import McaEvent, McaStep, json_ready, protocol_file_sha256
from mca_runtime.motion import SAMPLE_TIME, SimCommand, VehicleMotion, VehicleSample
from mca_runtime.simulator.definition import SimulatorDefinition

__all__ = ["FilterMca", "make_filter_mca"]


def _translation(washout: Washout, dt: float) -> PositionSection:
    """Acceleration → position through the washout: ``W₂(s) / s² = 1 / (s² + 2Dωs + ω²)``."""
    return PositionSection([1.0], washout.denominator(), dt)


def _rotation(washout: Washout, dt: float) -> PositionSection:
    """Rate → angle through the washout: ``W₂(s) / s = s / (s² + 2Dωs + ω²)``."""
    return PositionSection([1.0, 0.0], washout.denominator(), dt)


class FilterMca:
    """MCA_FILT as a :class:`~mca_runtime.mca.StreamingMca` (module docstring).

    Parameters
    ----------
    definition : SimulatorDefinition
        Limits, geometry and g.
    config : FilterMcaConfig
        From :func:`~mca_runtime.filter.config.load_filter_config`.
    dt : float
        Sample time [s].
    preset : str, optional
        Name of the ``[presets.NAME]`` table the configuration was built with (provenance).
    """

    kind = "filt"

    def __init__(
        self, definition: SimulatorDefinition, config: FilterMcaConfig, dt: float = SAMPLE_TIME,
        preset: str | None = None,
    ) -> None:
        self.definition, self.config, self.dt, self.preset = definition, config, dt, preset
        self._gravity = float(definition.gravity)
        s, d, w = config.scaling, config.divider, config.washout
        self._gains = (s.k_x, s.k_y, s.k_z, s.k_phi, s.k_theta, s.k_psi)
        self._tilt_split = (Section(*low_pass(d.tilt_x), dt), Section(*low_pass(d.tilt_y), dt))
        self._hexapod_split = (
            Section(*low_pass(d.hexapod_x), dt), Section(*low_pass(d.hexapod_y), dt)
        )
        self._yaw_split = Section(*low_pass(d.yaw), dt)
        self._heave_high_pass = Section(*high_pass(w.heave_high_pass), dt)
        rotations = {2, 6, 7, 8}  # DoF indices driven by a rate
        self._channels = tuple(
            (_rotation if index in rotations else _translation)(washout, dt)
            for index, washout in enumerate(w.channels)
        )
        self.tilt = Tilt(config.tilt, self._gravity, dt)
        self.prepositioning = Prepositioning(config.prepositioning, dt)
        self.supervisor = WorkspaceSupervisor(definition, config.supervision, dt)
        self.reset()

    def resolved_config(self) -> dict[str, object]:
        """Preset, every filter number (SI units, rad) and the defaults file's sha256."""
        return {"kind": self.kind, "preset": self.preset, "config": json_ready(self.config),
                "files": {DEFAULTS_FILE: protocol_file_sha256("mca", DEFAULTS_FILE)}}

    def reset(self) -> None:
        """Neutral pose at rest; every filter at rest."""
        sections = (*self._tilt_split, *self._hexapod_split, self._yaw_split,
                    self._heave_high_pass, *self._channels)
        for section in sections:
            section.reset()
        self.tilt.reset()
        self.prepositioning.reset()
        self.supervisor.reset()
        self._yaw = (0.0, 0.0)  # commanded ψ_IT, ψ_TH of the previous step
        self._last_input = (0.0, 0.0, self._gravity, 0.0, 0.0, 0.0, 0.0)

    def divide(self, a_x: float, a_y: float) -> tuple[tuple[float, float, float], ...]:
        """One step of the x/y frequency divider: ``((low, band, high)_x, (low, band, high)_y)``.

        Exposed for tests and plots (Fig. 3.10); :meth:`step` calls it.
        """
        parts = []
        for axis, a in enumerate((a_x, a_y)):
            low = self._tilt_split[axis].step(a)
            rest = a - low
            band = self._hexapod_split[axis].step(rest)
            parts.append((low, band, rest - band))
        return tuple(parts)

    def step(self, sample: VehicleSample) -> McaStep:
        """One 10 ms cycle: vehicle sample in, supervised 9-DoF command out."""
        pos, vel, acc, events, tilt = self.desired(sample, self._yaw)
        pos, vel, acc, supervision_events = self.supervisor.step(sample.t, pos, vel, acc)
        events.extend(supervision_events)
        self._yaw = (pos[2], pos[8])
        modes = self.supervisor.modes
        diagnostics = {"tripod_mode": modes["tripod"], "hexapod_mode": modes["hexapod"], **tilt}
        command = SimCommand(sample.t, np.array(pos), np.array(vel), np.array(acc))
        return McaStep(command, diagnostics, tuple(events))

    def desired(
        self, sample: VehicleSample, frames: tuple[float, float]
    ) -> tuple[list[float], list[float], list[float], list[McaEvent], dict[str, float]]:
        """Run steps 1-5 of one cycle: the desired 9-DoF motion before the workspace supervision.

        Parameters
        ----------
        sample : VehicleSample
        frames : tuple of float
            ψ_IT, ψ_TH commanded in the previous cycle [rad]: the frames the tripod and
            hexapod accelerations are rotated into (:meth:`step` passes its own command;
            MCA_HYB, which supervises the sum of this motion and its reference, the sum's).

        Returns
        -------
        pos, vel, acc : list of 9 floats
            Desired DoF positions, velocities, accelerations.
        events : list of McaEvent
            ``input_nonfinite`` if the sample had to be replaced.
        tilt : dict
            Tilt angles and rates (diagnostics).
        """
        f_x, f_y, f_z = sample.f.tolist()
        w_x, w_y, w_z = sample.omega.tolist()
        values = (f_x, f_y, f_z, w_x, w_y, w_z, sample.speed)
        events: list[McaEvent] = []
        if not math.isfinite(sum(values)):
            events.append(McaEvent(sample.t, "input_nonfinite", {
                "f": [f_x, f_y, f_z], "omega": [w_x, w_y, w_z], "speed": sample.speed,
                "action": "previous sample used",
            }))
            f_x, f_y, f_z, w_x, w_y, w_z, speed = self._last_input
        else:
            self._last_input, speed = values, sample.speed
        k = self._gains
        (low_x, band_x, high_x), (low_y, band_y, high_y) = self.divide(k[0] * f_x, k[1] * f_y)
        yaw = k[5] * w_z
        yaw_low = self._yaw_split.step(yaw)
        tilt_roll, tilt_pitch = self.tilt.step(low_x, low_y)

        psi_it, psi_th = frames
        c, s = math.cos(psi_it + psi_th), math.sin(psi_it + psi_th)
        c_t, s_t = math.cos(psi_th), math.sin(psi_th)
        ch = self._channels
        inputs = (
            c * band_x - s * band_y,          # tripod x, in I
            s * band_x + c * band_y,          # tripod y, in I
            yaw_low,                          # tripod ψ
            c_t * high_x - s_t * high_y,      # hexapod x, in T
            s_t * high_x + c_t * high_y,      # hexapod y, in T
            self._heave_high_pass.step(k[2] * (f_z - self._gravity)),
            k[3] * w_x,                       # hexapod φ (plus tilt)
            k[4] * w_y,                       # hexapod θ (plus tilt)
            yaw - yaw_low,                    # hexapod ψ
        )
        pos, vel, acc = [], [], []
        for channel, u in zip(ch, inputs, strict=True):
            p, v, a = channel.step(u)
            pos.append(p)
            vel.append(v)
            acc.append(a)
        for index, (p, v, a) in ((6, tilt_roll), (7, tilt_pitch), (0, self.prepositioning.step(
                speed))):
            pos[index] += p
            vel[index] += v
            acc[index] += a
        tilt = {
            "tilt_phi": tilt_roll[0],
            "tilt_theta": tilt_pitch[0],
            "tilt_rate_phi": tilt_roll[1],
            "tilt_rate_theta": tilt_pitch[1],
        }
        return pos, vel, acc, events, tilt


def make_filter_mca(
    definition: SimulatorDefinition,
    params: Mapping[str, str],
    manoeuvre: VehicleMotion | None = None,
) -> FilterMca:
    """Build the ``filt`` MCA (the factory of :data:`~mca_runtime.mca.MCA_FACTORIES`).

    Parameters
    ----------
    definition : SimulatorDefinition
    params : mapping of str to str
        Parameters (:func:`~mca_runtime.filter.config.load_filter_config`).
    manoeuvre : VehicleMotion, optional
        Not used by MCA_FILT (it does not look ahead); its sample time must be
        :data:`~mca_runtime.motion.SAMPLE_TIME` if given.

    Raises
    ------
    McaConfigError
        A parameter is unknown or out of range, or the pre-positioning offsets do not fit
        the tripod's x range.
    """
    if manoeuvre is not None and abs(manoeuvre.dt - SAMPLE_TIME) > 1e-9:
        raise McaConfigError(
            f"manoeuvre {manoeuvre.name!r}: MCA filt runs at {SAMPLE_TIME} s, "
            f"the manoeuvre is sampled at {manoeuvre.dt} s"
        )
    config = load_filter_config(params)
    reach = (1.0 - config.supervision.position_margin) * float(definition.dof_limits.position[0])
    pre = config.prepositioning
    for name, offset in (("rear_m", pre.rear), ("front_m", pre.front),
                         ("max_offset_m", pre.max_offset)):
        if offset >= 0.5 * reach:
            raise McaConfigError(
                f"MCA filt parameter 'prepositioning.{name}': expected less than half the "
                f"tripod x range ({0.5 * reach:.3f} m of {definition.name}), got {offset} m"
            )
    return FilterMca(definition, config, preset=params.get("preset"))
