"""What the robot's sensors report: the 6-axis F/T reading, the human-force estimate, the encoder.

Pure numpy/Python: the MuJoCo shell hands over the true wrench (``ft_force``, ``ft_torque``: the
wrench the carriage exerts on the handle subtree, in the ``ft_site`` frame) and the true
position; this module adds what a real sensor adds, in one frame, the sensor's own:

* the **measured wrench** ``w_meas = w_true + noise + bias``, noise white per axis (std
  ``noise_n`` for all six axes) and the bias a force of ``bias_n`` along the motion axis;
* the **axial reading** ``f_meas = u . F_meas``, with ``u`` the motion axis (world +x) expressed
  in the sensor frame: the force component the controller uses;
* the **human-force estimate** of the controller, ``f_h = -LP(f_meas) + m_comp a_cmd``: the
  reading with its sign flipped (the sensor sees the carriage's force on the handle), an optional
  first-order low-pass, plus the handle's inertia (it sits between sensor and hand) added back
  with the admittance's commanded acceleration;
* the **encoder**: the position quantised to ``position_resolution_m``.

The loop passes each reading to the controller one tick after the state it belongs to: MuJoCo's
sensor data after ``mj_step`` belong to the state the step started from, a natural 1 ms delay.
``delay_ticks`` more control periods of transport delay (a bus, a filter's group delay, a
remote controller) hold each reading back further: the controller at tick ``i`` acts on the
reading of tick ``i - 1 - delay_ticks``; before the run has that many readings, on the initial
one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .filters import lowpass_alpha


@dataclass(frozen=True)
class SensorModel:
    """Noise, bias, low-pass, inertia compensation and quantisation of the robot's sensors.

    Attributes:
        noise_n: Standard deviation of white noise on every F/T axis [N] (and [N m]).
        bias_n: Constant force bias along the motion axis [N].
        lowpass_hz: Cut-off of the first-order low-pass of the axial reading (0 = off) [Hz].
        handle_mass_compensation_kg: Mass added back with the commanded acceleration [kg].
        position_resolution_m: Encoder resolution (0 = exact) [m].
        axis_site: Motion axis (world +x) in the sensor frame, shape ``(3,)`` [-].
        dt_s: Control period [s].
        delay_ticks: Extra transport delay of the force reading [control periods].
    """

    noise_n: float
    bias_n: float
    lowpass_hz: float
    handle_mass_compensation_kg: float
    position_resolution_m: float
    axis_site: tuple[float, float, float]
    dt_s: float
    delay_ticks: int = 0

    @property
    def alpha(self) -> float:
        """Smoothing factor of the low-pass per control tick (1 = off)."""
        return lowpass_alpha(cutoff_hz=self.lowpass_hz, dt_s=self.dt_s)

    def draw_noise(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Noise of ``n`` readings, shape ``(n, 6)`` [N, N m]; drawn in tick order from ``rng``."""
        return rng.standard_normal((n, 6)) * self.noise_n

    def axial_noise(self, noise6: np.ndarray) -> np.ndarray:
        """The axial part ``u . noise_F`` of drawn noise, shape ``(n,)`` [N]."""
        return noise6[:, :3] @ np.asarray(self.axis_site)

    def axial(self, fx: float, fy: float, fz: float, noise_axial: float) -> float:
        """Axial reading ``u . (F_true + noise + bias u)`` of one tick [N] (plain floats)."""
        u0, u1, u2 = self.axis_site
        return u0 * fx + u1 * fy + u2 * fz + noise_axial + self.bias_n

    def measure(self, wrench_true: np.ndarray, noise6: np.ndarray) -> np.ndarray:
        """Measured wrench of a block of readings, shape ``(n, 6)``: true + noise + bias."""
        meas = wrench_true + noise6
        meas[:, :3] += self.bias_n * np.asarray(self.axis_site)
        return meas

    def encoder(self, x_m: np.ndarray) -> np.ndarray:
        """Encoder reading of positions ``x_m`` [m] (rounded to the resolution)."""
        res = self.position_resolution_m
        return np.round(x_m / res) * res if res > 0.0 else np.array(x_m, dtype=float)
