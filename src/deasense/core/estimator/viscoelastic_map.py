"""The viscoelastic-aware map (``visco_tau`` > 0): the stroke read from the static part of C.

A silicone film is viscoelastic, and so is the capacitance of a DEA: the electroded part
relaxes behind the stroke with the film (the plant's ``c_visco``: C = C0 (s + c_visco (e -
e_v)), e_v the Maxwell branch).  A static calibration map, the paper's cubic (Sec. III.D),
reads that transient as a stroke: in the snap-throughs it is most of the error left.

The map's input is therefore the static capacitance C_s, with the measured C modelled as
C_s plus ``visco_k`` times its high-passed part, a first-order relaxation of time constant
``visco_tau``::

    C_hat = C_s + k (C_s - LP(C_s)),   tau LP' = C_s - LP,

inverted sample by sample with the low-pass of the last sample (explicit: T_s << tau)::

    C_s,k = (C_hat,k + k LP_{k-1}) / (1 + k),   LP_k = LP_{k-1} + (T_s / tau)(C_s,k - LP_{k-1}),

and ``d_hat`` = map(C_s); ``C_hat`` stays the capacitance estimate.  With the drift tracker
(``drift_track`` = 1, :mod:`.drift_tracker`, which wraps this stage and reads C_s in
``core.C_static``) the map reads C_s corrected by the tracker's last estimates, the outputs
``drift_gain`` and ``drift_offset``: (C_s - drift_offset) / (1 + drift_gain).  (k, tau) are identified on
the calibration run with the map (:func:`deasense.analysis.calibration_fit.fit_viscoelastic_map`:
the pair whose refitted map leaves the smallest residual there).  For the first
``WARM_TIME`` the low-pass follows C_hat (the RLS is still converging from C_init); while the
excitation monitor holds the estimates (``excited`` = 0) the low-pass stands and ``d_hat``
keeps its last good value.

Per sample: four products, the map.  Standard library only: this module runs inside the
estimator FMU.
"""
from __future__ import annotations

import math

from .calibration import FUNCTIONS as CALIBRATION_MAPS

#: span [s] after the first sample during which the low-pass follows C_hat
WARM_TIME = 0.02


def warm_samples(Ts: float) -> int:
    """Samples of :data:`WARM_TIME` at the sampling period Ts (at least 1)."""
    return max(1, int(round(WARM_TIME / Ts)))


def viscoelastic_map(core, p: dict, kernel: tuple) -> tuple:
    """Wrap a kernel (step, get, put): its d_hat is the map of the static capacitance."""
    kstep, kget, kput = kernel
    k = p["visco_k"]
    ik = 1.0 / (1.0 + k)
    a = p["T_s"] / p["visco_tau"]
    cref, a0, a1, a2, a3 = p["c_ref"], p["calib_a0"], p["calib_a1"], p["calib_a2"], p["calib_a3"]
    dmap = CALIBRATION_MAPS[p["calib_map"]]
    nwarm = warm_samples(p["T_s"])
    lp = p["C_init"]
    n = 0                           # samples seen, up to nwarm

    cubic = p["calib_map"] == 0
    tracked = bool(p["drift_track"])
    core.C_static = None            # C_s of the last sample, for the drift tracker

    def step(t, h, v, i):
        nonlocal lp, n
        kstep(t, h, v, i)           # raises before any change on a refused sample
        if not core.excited:        # held: d_hat keeps its last good value, LP stands
            return
        c = core.C_hat
        if n < nwarm:
            n += 1
            lp = c
            core.C_static = None
            return                  # the kernel's d_hat = map(C_hat) stands
        x = (c + k * lp) * ik
        lp += a * (x - lp)
        core.C_static = x
        if tracked:                 # the drift tracker's correction (it needs the cubic)
            u = (x - core.drift_offset) / (1.0 + core.drift_gain) / cref - 1.0
            core.d_hat = a0 + u * (a1 + u * (a2 + u * a3))
        elif cubic:                 # the paper's cubic written out (a call costs ~0.1 us)
            u = x / cref - 1.0
            core.d_hat = a0 + u * (a1 + u * (a2 + u * a3))
        else:
            core.d_hat = dmap(x, cref, a0, a1, a2, a3)

    def get():
        st = kget()
        st["viscoelastic_map"] = [lp, n]
        return st

    def put(st):
        nonlocal lp, n
        vs = [float(x) for x in st["viscoelastic_map"]]
        if len(vs) != 2 or not all(math.isfinite(x) for x in vs) or not 0 <= vs[1] <= nwarm:
            raise ValueError(f"viscoelastic_map state {st['viscoelastic_map']!r} is not "
                             f"[LP, samples 0..{nwarm}]")
        kput(st)
        lp, n = vs[0], int(vs[1])

    return step, get, put
