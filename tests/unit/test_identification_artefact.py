"""The paper-regressor mass artefact (docs/design.md, section 6), measured, not assumed.

ff-RLS (lam = 0.98, theta0 = 0, P0 = 1e4 I, as MATLAB rarx) on the paper's regressor
[x(t), x(t-1), x(t-2)] at 1 kHz: the mass direction [1, -2, 1] of the regressor carries only
T^2 x'' ~ 1e-6 m, so its information (~1e-10 over the 50-sample memory) is far below the prior's
1e-4 and the mass estimate a3 T^2 stays at its initial 0. The physical regressor [x'', x', x]
on the same data has no such problem.
"""

from __future__ import annotations

import numpy as np

from coopcarry.identification import (
    ForgettingFactor,
    arx_to_physical,
    paper_regressor,
    physical_regressor,
)

T = 1e-3
M, C, K = 0.8, 20.0, 200.0


def test_paper_regressor_ff_rls_reports_near_zero_mass_physical_does_not() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(1301) * T
    s = np.clip(t / 0.8, 0, 1)  # minimum jerk, 0.15 m in 0.8 s, starting at t = 0
    x = 0.15 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = np.where(t <= 0.8, 0.15 / 0.8 * (30 * s**2 - 60 * s**3 + 30 * s**4), 0.0)
    a = np.where(t <= 0.8, 0.15 / 0.64 * (60 * s - 180 * s**2 + 120 * s**3), 0.0)
    f = M * a + C * v + K * x + 0.05 * rng.standard_normal(t.size)
    xq = np.round(x / 1e-6) * 1e-6
    first = (t >= 0.05) & (t <= 0.5)

    paper = paper_regressor(time_s=t, position_m=xq, force_n=f)
    res = ForgettingFactor(0.98).run(paper.phi, paper.y)
    m_paper = arx_to_physical(res.theta, sample_time_s=T)[:, 0]
    # Measured: |m| <= 0.004 kg over 0.05-0.5 s (truth 0.8 kg).
    assert np.max(np.abs(m_paper[first])) < 0.05 * M

    phys = physical_regressor(time_s=t, position_m=xq, force_n=f, cutoff_hz=30.0)
    m_phys = ForgettingFactor(0.98).run(phys.phi, phys.y).theta[:, 0]
    # Measured: median 0.77 kg, range 0.49-0.85 kg over 0.05-0.5 s.
    assert abs(np.median(m_phys[first]) - M) < 0.1 * M
    assert np.min(m_phys[first]) > 0.5 * M
