"""DEAPlantCore: the circular out-of-plane DEA with its NBS + LBS bias system (Sec. II).

Electrical part, eq. (3) / Fig. 2: the charge q on C is the state,

    dq/dt = -[1/(Rl C) + 1/(Rs C)] q + v / Rs,        i = (v - q/C) / Rs,

with C(d), Rs(d, .) = Ra + 2 Re (2) and Rl(d) = rho eps / C(d) evaluated along the
mechanical trajectory inside every step, so the motional current (q dC/dt terms) is there.

Mechanics (lumped, along the out-of-plane stroke d of the inner frame):

    m d'' = F_el - F_mem(d, e_v) - F_lbs(d) - F_nbs(d) - c d' + F_ext,   F_el = 1/2 v_C^2 dC/dd,
    de_v/dt = (d^2/w^2 - e_v) / tau_v            (viscoelastic internal strain of the film),
    de_r/dt = (d^2/w^2 - e_r) / tau_e            (relaxing strain state of the electrodes' Rs),

see :mod:`deasense.membrane`, :mod:`deasense.springs`, :mod:`deasense.electrodes`.
``F_ext`` (input, default 0) is the mechanical port: the force a load exerts on the inner
frame, positive out of plane (towards larger d).  Like ``v`` it is reached at t + h (the
second half kick takes it, the first one the value of the previous step); it acts on the free
membrane only (drive 0: drives 1 and 2 impose the stroke).  A load sees the stiffness
-dF_net/dd of the membrane and the bias springs, which the NBS's negative rate makes
state-dependent and negative between the folds (docs/studies/actuator_load.md).

Timing (docs/ARCHITECTURE.md): ``step(t, h, v, d_in, dv, F_ext)`` receives the values the master
delivered at t.  The terminal voltage goes from the value received at the previous
communication point to the one received now, so it reaches ``v`` at t + h: the plant adds one
communication step of latency.  In between it is (parameter ``hold``) 0: a first-order hold
(piecewise linear); 1: the cubic Hermite through (v, dv) at both points, with ``dv`` the
amplifier's exact output slope ``dv_out`` (the continuous drive voltage).  The real amplifier output is
continuous, and the difference matters: for a piecewise-linear voltage the RC model (20) is
the exact discrete model, which hides the forward-Euler bias of Fig. 9/10; with hold 1 the
co-simulated bench is the continuous-data case (model 2's C bias (T_s/2)/K - 1, K =
tan(w T_s/2)/w: -0.03 % at 200 Hz .. -0.82 % at 1 kHz; model 5 exact; tests/cosim/
test_sensing_bench.py).  Hold 1 costs ~12 % more per plant step (benchmarks/bench_plant.py).
``d_in`` (drive 2) is a first-order hold.  ``v_dea`` and ``i`` are both reported at t + h.

Integration, per communication step h (one pass, no substeps, because the plant must stay
within a few microseconds per step):

1. velocity Verlet half kick with the force at t, drift to d(t + h) (needs no new force);
2. the electrical coefficients C, Rs, Rl are frozen at the midpoint stroke (d(t) + d(t+h))/2
   and q is advanced by the exact solution of (3) for the linear (hold 0) or cubic (hold 1)
   input: exponential plus the particular polynomial, so RC time constants shorter than h are
   integrated without error for frozen coefficients; e_v and e_r are advanced by their exact
   exponentials for the midpoint strain;
3. the forces at t + h (with v_C(t + h)) give the second half kick, damping taken implicitly.

The error is second order in the mechanical motion only, which is slow (tens of Hz) against
the 20 kHz step: the RMS current error against a solve_ivp (rtol 1e-10) solution of the same
equations is 2e-4 even for a lightly damped 1.1 mm, 20 Hz motion
(tests/core/test_plant.py).  For drive 1 and 2 the stroke is kinematic (stage formula / held d_in)
and only steps 2-3 run.

Defaults (the paper's device, NOTES 2; measured in tests/core/test_plant.py): a 5 mm wide annulus
(frames r 5 / 10 mm, electrodes 6-8.9 mm), so C(d) = C0 (1 + d^2 / (5 mm)^2).  The bias springs
pre-deflect the membrane to about half its width: at rest (0 V) d = 2.31 mm, C = 0.102 nF; at
2.5 kV d = 5.73 mm, C = 0.195 nF (C x1.9 over the 3.42 mm stroke; (dC/dd)/C is 0.15 /mm at
rest, 0.20 /mm from mid-range up).  Mid-range C = 0.139 nF, Rs C = 184 us, Rl ~ 18 GOhm.
Rs = 1.24-1.46 MOhm is mostly the 1 MOhm series resistor Ra (the usual current limiter of a
DEA high-voltage supply): the electrodes' part, 0.2-0.5 MOhm, carries the stretch, hysteresis
and rate dependence.  The field at 2.5 kV is 95.1 MV/m (E_bd 100 MV/m).  First resonance
23.7 Hz at rest, damping ratio 0.50.  Quasi-static sweep: jump up at 1.82 kV
(2.98 -> 5.27 mm), jump down at 0.98 kV (4.42 -> 2.41 mm); in a 250 V/s ramp the snap through
the NBS's unstable point lags the folds to 1.89 / 0.90 kV.

Rate dependence (the viscoelastic membrane).  The film's Maxwell branch is mu_v = 10 kPa (5 % of mu = 200 kPa)
with tau_v = 50 ms: a standard linear solid with a loss factor of at most
mu_v / (2 mu sqrt(1 + mu_v/mu)) = 0.024 (at 3.3 Hz), the order of a silicone film's (silicone
DE films show loss factors of a few hundredths, nearly flat over 0.1-10 Hz, against 0.3-1 for
the acrylic VHB 4910; G. Kofod / Michel et al., "A comparison between silicone and acrylic
elastomers as dielectric materials in electroactive polymer actuators", Polym. Int. 59 (2010)
391-399; the figure here is the order of magnitude recalled from that comparison, not a fit).
The former branch (mu_v 40 kPa, tau_v 0.2 s: loss factor 0.09 peaking at 0.7 Hz) is VHB-like
and held the membrane in the upper well: in the 0-2 Hz sweep it stayed above 4.5 mm after 6 s.
Now the stroke follows the full swing, snap-down and snap-up, in every cycle of the 0-2 Hz
sweep (every 1 s window within 0.3 mm of both ends of the calibration run's 2.32-5.59 mm) and
of the 0-10 Hz sweep up to about 4.5 Hz; it keeps snapping through the NBS both ways, with a
falling amplitude (3.2 mm peak-to-peak at 1-2 Hz, 2.6 mm at 5 Hz, 2.0 mm at 7 Hz), up to
7.1 Hz, and stays in the upper well above (1.3-1.5 mm), where the voltage cycle is shorter
than the snap-down.  Rs stays hysteretic
and rate dependent by another mechanism: the carbon electrodes' resistance follows a strain
state e_r relaxing with tau_e = 0.2 s (piezoresistive relaxation of the filled electrode),
Re = Re0 s (1 + beta_h x + beta_r x^2) with x = e - e_r, which exerts no force.

Non-idealities of the real device (all off by default; their effect on Table IV is in the report of
``deasense reproduce``): ``c_voltage`` voltage-dependent thinning at a fixed stroke
(C x (1 + c_voltage v_C^2), with v_C of the previous point); ``c_visco`` C following the
film's viscoelastic state (C0 (s + c_visco (e - e_v)): a branch-dependent C-d map);
``eps_shift`` / ``eps_drift`` permittivity changed for the run / drifting during it;
``drift_c0`` / ``drift_cs`` the session drift of the C-stroke map, C = C0 (s (1 + drift_c0 g) +
drift_cs g (s - 1)) with g = 1 - exp(-t_s / drift_tau) on the session clock t_s =
session_start + t - t0 (each experiment binds its session_start: the validation runs come
minutes after the calibration run), F_el with the same factor.  The current channel's phase
lag is the amplifier's ``i_lag_tau``.  ``ssp/PaperDevice.ssv`` combines them into the paper's
device (docs/guide/paper_device.md).

Why these figures (measured with the whole self-sensing chain, docs/ARCHITECTURE.md): the
paper maps C_hat to d by a cubic.  d = w sqrt(C/C0 - 1) is a square root with a vertical
tangent at the flat state, so a cubic fits it the worse the closer the stroke comes to d = 0:
over 1.3-5.1 mm (the first design, rest 1.3 mm) its best residual is 1.7 % of the stroke,
over 2.3-5.6 mm 0.6 %.  The stroke is capped at the top by breakdown.  The RLS noise of C_hat
grows with Rs C (the regression (20) takes C from theta_1 + theta_2 = T_s / C, a small
difference of two terms of size Rs), so Rs is kept nearly flat along the stroke around the
paper's Rs C ~ 190 us instead of growing like the stretch squared from 1.2 to 2.3 MOhm.

Energy book-keeping (outputs): energy_in = integral of v i; energy_dissipated in Rs and Rl;
energy_converted = work of F_el on the mechanics; energy_stored = q^2 / 2C, so
energy_in = energy_stored - energy_stored(t0) + energy_dissipated + energy_converted.

Standard library only: this module runs inside the FMU.
"""
from __future__ import annotations

import math

from . import electrodes, membrane, springs
from ..errors import BreakdownError, ParameterError, StepError
from ..params import (TIME_TOL_STEP, TIME_TOL_TIME, CoreBase, Param, Signal, check_finite, check_step,
                      resolve)

_INF = float("inf")

HOLDS = {0: "first-order hold of v (piecewise-linear voltage)",
         1: "cubic Hermite from (v, dv) at consecutive communication points"}

DRIVES = {0: "free membrane driven by the voltage and the bias springs",
          1: "linear stage imposing a sinusoidal stroke (stage_stroke peak-to-peak at stage_freq)",
          2: "stroke imposed by the input d_in"}

PARAMETERS: tuple[Param, ...] = (
    Param("drive", 0, "", "mechanical drive: 0 free membrane, 1 linear stage (Fig. 7), "
          "2 stroke from input d_in", 0, 2, integer=True, choices=DRIVES),
    Param("stage_stroke", 5e-3, "m", "peak-to-peak stroke of the linear stage (drive 1)",
          0.0, 0.03),
    Param("stage_freq", 1.0, "Hz", "frequency of the linear stage motion (drive 1)", 0.0, 1000.0),
    Param("stage_offset", 0.0, "m", "stroke at the bottom of the stage travel (drive 1); "
          "d = stage_offset + stage_stroke/2 (1 - cos(2 pi stage_freq (t - t0)))", -0.03, 0.03),
    Param("r_in", 5e-3, "m", "radius of the rigid inner frame (inner edge of the membrane)",
          1e-4, 0.5),
    Param("r_out", 10e-3, "m", "radius of the rigid outer frame (outer edge of the membrane)",
          1e-4, 0.5),
    Param("r_el_in", 6e-3, "m", "inner radius of the electrodes (r_in <= r_el_in < r_el_out)",
          1e-4, 0.5),
    Param("r_el_out", 8.9e-3, "m", "outer radius of the electrodes (r_el_out <= r_out)",
          1e-4, 0.5),
    Param("t_film", 50e-6, "m", "thickness of the film before pre-stretch", 1e-7, 1e-2),
    Param("t0", 40e-6, "m", "thickness of the pre-stretched flat membrane (t0 <= t_film)",
          1e-7, 1e-2),
    Param("eps_r", 2.8, "", "relative permittivity of the film", 1.0, 100.0),
    Param("C10", 0.1e6, "Pa", "Yeoh coefficient C10 (shear modulus mu = 2 C10)", 1.0, 1e9),
    Param("C20", 0.0, "Pa", "Yeoh coefficient C20 (strain stiffening; 0: neo-Hookean)",
          0.0, 1e9),
    Param("mu_v", 0.01e6, "Pa", "modulus of the viscoelastic (Maxwell) branch, 5 % of mu: loss "
          "factor <= 0.025, a silicone film's (membrane.py); 0 disables it", 0.0, 1e9),
    Param("tau_v", 0.05, "s", "relaxation time of the viscoelastic branch", 1e-4, 1e4),
    Param("tau_e", 0.2, "s", "relaxation time of the electrodes' resistance (piezoresistive "
          "relaxation of the carbon electrode: Rs hysteresis and rate dependence)", 1e-4, 1e4),
    Param("mass", 4e-3, "kg", "moving mass (inner frame and spring ends)", 1e-6, 10.0),
    Param("damping", 0.61, "N.s/m", "viscous damping of the stroke (air, membrane losses, guides; damping ratio ~0.5 at rest)", 0.0, 1e3),
    Param("k_lbs", 24.5, "N/m", "rate of the linear bias spring (LBS)", 0.0, 1e6),
    Param("x_lbs", 14.48e-3, "m", "stroke at which the LBS is unloaded (beyond the range: "
          "pre-compressed, pushing the membrane out of plane)", -1.0, 1.0),
    Param("k_nbs", 132.6, "N/m", "axial rate of each bar of the NBS (von Mises truss)",
          0.0, 1e6),
    Param("L_nbs", 4.43e-3, "m", "free length of each NBS bar", 1e-5, 1.0),
    Param("a_nbs", 2.807e-3, "m", "axial span of each NBS bar when the truss is flat "
          "(a_nbs < L_nbs: pre-compressed, negative rate)", 1e-5, 1.0),
    Param("x_nbs", 3.804e-3, "m", "stroke at which the NBS truss is flat (its unstable point)",
          -1.0, 1.0),
    Param("R_a", 1.0e6, "Ohm", "external series resistance Ra of eq. (2): current-limiting / filter resistor and cables",
          0.0, 1e9),
    Param("R_e0", 0.1e6, "Ohm", "resistance of one electrode of the flat membrane", 1.0, 1e10),
    Param("beta_h", 0.4, "", "electrode resistance: linear coefficient of the viscoelastic "
          "overstress strain (hysteresis in d)", -1e3, 1e3),
    Param("beta_r", 0.6, "", "electrode resistance: quadratic coefficient of the overstress "
          "strain (rise with the mechanical frequency); beta_h^2 < 4 beta_r", 0.0, 1e4),
    Param("rho_l", 1e11, "Ohm.m", "volume resistivity of the film (Rl C = rho_l eps0 eps_r)",
          1e3, 1e20),
    Param("E_bd", 100e6, "V/m", "electrical breakdown strength of the film", 1e5, 1e10),
    Param("hold", 0, "", "voltage between communication points: 0 first-order hold of v; "
          "1 cubic Hermite from (v, dv) at consecutive points (continuous, as the real amplifier "
          "output; the SSPs bind 1)", 0, 1, integer=True, choices=HOLDS),
    # Non-idealities of the real device, all off by default.
    Param("c_voltage", 0.0, "1/V2", "voltage-dependent thinning at fixed stroke: C = C(d) "
          "(1 + c_voltage v_C^2) (e.g. 2e-9: +1.2 % at 2.5 kV)", 0.0, 1e-6),
    Param("c_visco", 0.0, "", "capacitance following the viscoelastic state: C = C0 (s + c_visco "
          "(e - e_v)), a branch-dependent C-d map (loading above unloading)", -10.0, 10.0),
    Param("eps_shift", 0.0, "", "relative change of the permittivity for the whole run (e.g. "
          "temperature between the calibration and this run)", -0.5, 0.5),
    Param("eps_drift", 0.0, "1/s", "slow relative drift of the permittivity during the run, "
          "eps_r (1 + eps_shift + eps_drift (t - t0))", -0.01, 0.01),
    # The session drift of the capacitance-stroke map (the paper device, docs/guide/paper_device.md).
    Param("drift_c0", 0.0, "", "session drift of the flat-state capacitance (permittivity and "
          "electrode coverage of the film), reached as 1 - exp(-t_s / drift_tau) on the session "
          "clock t_s = session_start + t - t0", -0.2, 0.2),
    Param("drift_cs", 0.0, "", "session drift of the strain term of C(d): C = C0 (s (1 + drift_c0 g) "
          "+ drift_cs g (s - 1)), g = 1 - exp(-t_s / drift_tau) (the strain sensitivity of the "
          "electrode coverage changing as the electrodes condition)", -0.5, 0.5),
    Param("drift_tau", 300.0, "s", "time constant of the session drift (warm-up and conditioning "
          "of the device on the bench)", 1e-3, 1e7),
    Param("session_start", 0.0, "s", "start of this run on the session clock, counted from the "
          "start of the calibration run (the experiments bind it; it matters only with a "
          "session drift)", 0.0, 1e7),
)

INPUTS: tuple[Signal, ...] = (
    Signal("v", "V", "voltage applied by the amplifier (first-order hold, reached at t+h)", 0.0),
    Signal("d_in", "m", "imposed stroke, used when drive = 2 (first-order hold)", 0.0),
    Signal("dv", "V/s", "slope of the applied voltage at the communication point (amplifier.dv_out; "
           "used when hold = 1)", 0.0),
    Signal("F_ext", "N", "external force on the moving inner frame, positive out of plane (the "
           "direction in which d grows; a load pulling the frame back towards the flat membrane "
           "is negative); drive 0 only; 0: no load (first-order hold, reached at t+h)", 0.0),
)

OUTPUTS: tuple[Signal, ...] = (
    Signal("v_dea", "V", "terminal voltage of the DEA"),
    Signal("i", "A", "current into the DEA (positive when charging)"),
    Signal("d", "m", "out-of-plane stroke of the inner frame"),
    Signal("C", "F", "true capacitance C(d)"),
    Signal("Rs", "Ohm", "true series resistance Ra + 2 Re (eq. 2)"),
    Signal("Rl", "Ohm", "true leakage resistance rho eps / C"),
    Signal("v_C", "V", "voltage across the capacitance q / C"),
    Signal("q", "C", "charge on the capacitance"),
    Signal("velocity", "m/s", "stroke velocity dd/dt"),
    Signal("E_field", "V/m", "electric field in the film v_C / t(d)"),
    Signal("F_el", "N", "electrostatic force 1/2 v_C^2 dC/dd"),
    Signal("F_mem", "N", "membrane force (hyperelastic + viscoelastic) towards the flat state"),
    Signal("F_bias", "N", "force of LBS + NBS on the membrane (positive out of plane)"),
    Signal("energy_in", "J", "electrical energy delivered at the terminals since initialize"),
    Signal("energy_stored", "J", "electrostatic energy q^2 / (2 C) now"),
    Signal("energy_dissipated", "J", "energy dissipated in Rs and Rl since initialize"),
    Signal("energy_converted", "J", "electrical energy converted into mechanical work by F_el "
           "since initialize"),
)

# Everything that evolves; outputs are included so that a restore needs no recomputation.
_STATE_KEYS = ("_t", "_q", "_d", "_vel", "_acc", "_ev", "_er", "_v_prev", "_dv_prev", "_din_prev",
               "_t0",
               "_e_in", "_e_rs", "_e_rl", "_e_conv") + tuple(s.name for s in OUTPUTS)


def derived_constants(p: dict) -> dict:
    """Geometry and material constants derived from the parameters (used by the core and tests)."""
    w = p["r_out"] - p["r_in"]
    eps = membrane.EPS0 * p["eps_r"]
    return {
        "w": w,
        "c0": membrane.flat_capacitance(p["eps_r"], p["r_el_in"], p["r_el_out"], p["t0"]),
        "lam_p": membrane.prestretch(p["t_film"], p["t0"]),
        "vol": membrane.annulus_area(p["r_in"], p["r_out"]) * p["t0"],
        "tau_l": p["rho_l"] * eps,
    }


def check_parameters(p: dict) -> None:
    """Cross-parameter checks that a single range cannot express; ParameterError names the culprit."""
    if not p["r_out"] > p["r_in"]:
        raise ParameterError(f"parameter r_out = {p['r_out']:g} m must exceed r_in = {p['r_in']:g} m")
    if p["r_el_in"] < p["r_in"]:
        raise ParameterError(f"parameter r_el_in = {p['r_el_in']:g} m is inside the inner frame "
                             f"r_in = {p['r_in']:g} m")
    if not p["r_el_out"] > p["r_el_in"]:
        raise ParameterError(f"parameter r_el_out = {p['r_el_out']:g} m must exceed "
                             f"r_el_in = {p['r_el_in']:g} m")
    if p["r_el_out"] > p["r_out"]:
        raise ParameterError(f"parameter r_el_out = {p['r_el_out']:g} m is outside the outer frame "
                             f"r_out = {p['r_out']:g} m")
    if p["t0"] > p["t_film"]:
        raise ParameterError(f"parameter t0 = {p['t0']:g} m exceeds t_film = {p['t_film']:g} m: "
                             f"a pre-stretch cannot thicken the film")
    if p["beta_h"] != 0.0 and not p["beta_h"] ** 2 < 4.0 * p["beta_r"]:
        raise ParameterError(f"parameter beta_h = {p['beta_h']:g} needs beta_h^2 < 4 beta_r "
                             f"(beta_r = {p['beta_r']:g}) to keep the electrode resistance positive")


# ---------------------------------------------------------------------------------------------
# Static force balance (used by initialize, by the sweep helpers and by the tests)

def static_net_force(p: dict, d: float, v: float, k: dict | None = None,
                     f_ext: float = 0.0) -> float:
    """Net static force along +d at stroke d under the constant terminal voltage v [N].

    Relaxed membrane (e_v = e, so no overstress and x = 0 in Re), DC voltage divider
    v_C = v Rl / (Rs + Rl), plus the constant external force ``f_ext`` [N] (input F_ext).
    Positive: the membrane is pushed towards larger d.
    """
    k = k or derived_constants(p)
    w, c0 = k["w"], k["c0"]
    c = membrane.capacitance(d, c0, w)
    rs = electrodes.series_resistance(d, 0.0, p["R_a"], p["R_e0"], w, p["beta_h"], p["beta_r"])
    rl = electrodes.leakage_resistance(c, k["tau_l"])
    v_c = v * rl / (rs + rl)
    return (membrane.electrostatic_force(v_c, d, c0, w)
            - membrane.equilibrium_force(d, p["C10"], p["C20"], k["lam_p"], k["vol"], w)
            - springs.lbs_force(d, p["k_lbs"], p["x_lbs"])
            - springs.nbs_force(d, p["k_nbs"], p["L_nbs"], p["a_nbs"], p["x_nbs"]) + f_ext)


def static_stroke(p: dict, v: float, d_start: float = 0.0, step: float = 2e-5,
                  limit: float = 0.2, f_ext: float = 0.0) -> float:
    """Stable static equilibrium reached quasi-statically from ``d_start`` at voltage v [m]
    (and the constant external force ``f_ext`` [N]).

    The stroke moves the way the net force pushes it, so from d_start we march (in steps of
    ``step``) in that direction until the net force changes sign, then bisect to machine
    precision.  The root found has the net force decreasing through zero: it is stable.
    From d_start = 0 (flat membrane) this is the branch the bias system selects on assembly;
    from the previous equilibrium it follows a branch through a voltage sweep and jumps
    where the branch ends (the NBS snap-through).  Raises ParameterError when no equilibrium
    lies within ``limit`` of d_start.
    """
    k = derived_constants(p)
    f0 = static_net_force(p, d_start, v, k, f_ext)
    if f0 == 0.0:
        return d_start
    direction = 1.0 if f0 > 0.0 else -1.0
    a, fa = d_start, f0
    n = int(limit / step) + 1
    for _ in range(n):
        b = a + direction * step
        fb = static_net_force(p, b, v, k, f_ext)
        if (fb > 0.0) != (fa > 0.0) or fb == 0.0:
            break
        a, fa = b, fb
    else:
        raise ParameterError(f"no static equilibrium within {limit:g} m of d = {d_start:g} m at "
                             f"v = {v:g} V, F_ext = {f_ext:g} N: check the bias springs (k_lbs, "
                             f"x_lbs, k_nbs, L_nbs, a_nbs, x_nbs)")
    lo, hi = (a, b) if direction > 0 else (b, a)
    flo = static_net_force(p, lo, v, k, f_ext)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid == lo or mid == hi:
            break
        fm = static_net_force(p, mid, v, k, f_ext)
        if (fm > 0.0) == (flo > 0.0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


def quasi_static_sweep(p: dict, voltages, d_start: float = 0.0, f_ext: float = 0.0) -> list:
    """Static strokes along a sequence of voltages, each starting from the previous one."""
    out, d = [], d_start
    for v in voltages:
        d = static_stroke(p, v, d, f_ext=f_ext)
        out.append(d)
    return out


# ---------------------------------------------------------------------------------------------

class DEAPlantCore(CoreBase):
    """Electro-mechanical model of the self-sensing DEA; see the module docstring.

    INPUTS ``v`` [V], ``d_in`` [m], ``dv`` [V/s], ``F_ext`` [N]; OUTPUTS are attributes named as
    in :data:`OUTPUTS`.
    """

    PARAMETERS = PARAMETERS
    INPUTS = INPUTS
    OUTPUTS = OUTPUTS

    def __init__(self, **params):
        p = resolve(PARAMETERS, params)
        check_parameters(p)
        self.params = p
        k = derived_constants(p)
        self.constants = k
        w = k["w"]
        lp2 = k["lam_p"] ** 2
        self._drive = p["drive"]
        # Constants of the hot path, packed once so step() unpacks one tuple instead of
        # doing dozens of dict/attribute look-ups per step.
        self._k = (
            1.0 / (w * w),                        # iw2
            k["c0"],                              # c0
            1.0 / k["tau_l"],                     # 1/(Rl C): constant (electrodes.leakage_resistance)
            k["tau_l"],
            p["R_a"], 2.0 * p["R_e0"], p["beta_h"], p["beta_r"],
            lp2, 1.0 / (lp2 * lp2),               # lam_p^2, lam_p^-4
            2.0 * k["vol"] * p["C10"] / (w * w),  # Yeoh: F = d (A1 + A2 (I1-3)) (lp2 - lp4i / s^2)
            4.0 * k["vol"] * p["C20"] / (w * w),
            2.0 * k["vol"] * p["mu_v"] / (w * w),  # overstress: F = B d (e - e_v)
            p["k_lbs"], p["x_lbs"],
            2.0 * p["k_nbs"], p["L_nbs"], p["a_nbs"] ** 2, p["x_nbs"],
            1.0 / (p["t0"] * p["t0"]), p["E_bd"] ** 2,
            p["damping"], 1.0 / p["mass"],
        )
        self._hold = p["hold"]
        self._cv, self._cx = p["c_voltage"], p["c_visco"]
        self._eps = (1.0 + p["eps_shift"], p["eps_drift"])
        self._nonideal = (p["c_voltage"] != 0.0 or p["c_visco"] != 0.0 or p["eps_shift"] != 0.0
                          or p["eps_drift"] != 0.0)
        self._drift = (p["drift_c0"], p["drift_cs"], p["drift_tau"], p["session_start"])
        if p["drift_c0"] != 0.0 or p["drift_cs"] != 0.0:
            self._nonideal = True
        self._hcache = None
        self._hk = None
        self._initialized = False

    # -- helpers -------------------------------------------------------------------------------
    def _per_h(self, h: float):
        """Constants that depend on the step size; cached because h rarely changes."""
        p = self.params
        m, c = p["mass"], p["damping"]
        dech = math.exp(-0.5 * h / p["tau_v"])
        derh = math.exp(-0.5 * h / p["tau_e"])
        hk = (0.5 * h, h / 6.0, dech, dech * dech, 0.5 * h / m, 1.0 / (1.0 + 0.5 * h * c / m),
              derh, derh * derh)
        self._hcache, self._hk = h, hk
        return hk

    def stage_position(self, t: float) -> tuple[float, float]:
        """Stroke and velocity imposed by the linear stage (drive 1) at time t."""
        p = self.params
        om = 2.0 * math.pi * p["stage_freq"]
        half = 0.5 * p["stage_stroke"]
        ph = om * (t - self._t0)
        return p["stage_offset"] + half * (1.0 - math.cos(ph)), half * om * math.sin(ph)

    def _set_outputs_static(self, v: float, d: float, vel: float, ev: float, q: float):
        """Outputs from the state (used by initialize); the step inlines the same formulas."""
        p, k = self.params, self.constants
        w, c0 = k["w"], k["c0"]
        x = d * d / (w * w) - self._er
        c = self._c_initial
        rs = electrodes.series_resistance(d, x, p["R_a"], p["R_e0"], w, p["beta_h"], p["beta_r"])
        v_c = q / c
        self.v_dea = v
        self.i = (v - v_c) / rs
        self.d = d
        self.C = c
        self.Rs = rs
        self.Rl = electrodes.leakage_resistance(c, k["tau_l"])
        self.v_C = v_c
        self.q = q
        self.velocity = vel
        self.E_field = membrane.electric_field(v_c, d, p["t0"], w)
        self.F_el = membrane.electrostatic_force(v_c, d, c0, w) * c / membrane.capacitance(d, c0, w)
        self.F_mem = membrane.membrane_force(d, ev, p["C10"], p["C20"], k["lam_p"], p["mu_v"],
                                             k["vol"], w)
        self.F_bias = -(springs.lbs_force(d, p["k_lbs"], p["x_lbs"])
                        + springs.nbs_force(d, p["k_nbs"], p["L_nbs"], p["a_nbs"], p["x_nbs"]))
        self.energy_stored = 0.5 * q * v_c
        self.energy_in = self._e_in
        self.energy_dissipated = self._e_rs + self._e_rl
        self.energy_converted = self._e_conv

    # -- contract ------------------------------------------------------------------------------
    def capacitance_factor(self, t: float, v_c: float) -> float:
        """C / C(d) from the non-idealities that do not depend on the stroke (1 with them off):
        permittivity (eps_shift, eps_drift) and voltage-dependent thinning (c_voltage)."""
        g = self._eps[0] + self._eps[1] * (t - self._t0)
        return g * (1.0 + self._cv * v_c * v_c)

    def drift_terms(self, t: float) -> tuple[float, float]:
        """The session drift at time t: (1 + drift_c0 g, drift_cs g) with g = 1 - exp(-t_s /
        drift_tau) on the session clock t_s = session_start + t - t0, so that C = C0 (s (1 +
        drift_c0 g) + drift_cs g (s - 1)) (times :meth:`capacitance_factor`); (1, 0) without
        a drift."""
        a, b, tau, start = self._drift
        if a == 0.0 and b == 0.0:
            return 1.0, 0.0
        g = 1.0 - math.exp(-(start + t - self._t0) / tau)
        return 1.0 + a * g, b * g

    def initialize(self, t0: float = 0.0, v: float | None = None, d_in: float | None = None,
                   dv: float | None = None, F_ext: float | None = None) -> None:
        """Static equilibrium at t0 for the start values of v and F_ext (0 V, 0 N unless
        ``v`` / ``F_ext`` are given).

        drive 0: the stable equilibrium reached from the flat membrane (:func:`static_stroke`);
        drive 1: the stage position at t0 (= stage_offset); drive 2: the start value of d_in.
        The membrane is relaxed (no overstress), at rest, and q is the DC charge C v Rl/(Rs+Rl),
        so a run starts without a transient.  ``v`` / ``d_in`` / ``dv`` / ``F_ext`` override the
        inputs' start values.
        """
        v = INPUTS[0].start if v is None else float(v)
        d_in = INPUTS[1].start if d_in is None else float(d_in)
        dv = INPUTS[2].start if dv is None else float(dv)
        f_ext = INPUTS[3].start if F_ext is None else float(F_ext)
        check_finite("dv", dv, t0)
        check_finite("F_ext", f_ext, t0)
        if not math.isfinite(t0):
            raise StepError(f"initial time t0 = {t0!r} is not finite")
        check_finite("v", v, t0)
        check_finite("d_in", d_in, t0)
        p, k = self.params, self.constants
        self._t0 = float(t0)
        drive = self._drive
        if drive == 0:
            d = static_stroke(p, v, 0.0, f_ext=f_ext)
        elif drive == 1:
            d = self.stage_position(t0)[0]
        else:
            d = d_in
        w = k["w"]
        ev = d * d / (w * w)
        c = membrane.capacitance(d, k["c0"], w)
        rs = electrodes.series_resistance(d, 0.0, p["R_a"], p["R_e0"], w, p["beta_h"], p["beta_r"])
        rl = electrodes.leakage_resistance(c, k["tau_l"])
        if self._drift[0] or self._drift[1]:
            da, db = self.drift_terms(t0)
            c = k["c0"] * (da * (1.0 + d * d / (w * w)) + db * (d * d / (w * w)))
        c *= self.capacitance_factor(t0, v * rl / (rs + rl))
        self._c_initial = c
        q = c * v * rl / (rs + rl)
        vel = self.stage_position(t0)[1] if drive == 1 else 0.0
        e_field = membrane.electric_field(q / c, d, p["t0"], w)
        if e_field > p["E_bd"]:
            raise BreakdownError(f"electric field E = {e_field / 1e6:.6g} MV/m exceeds the breakdown "
                                 f"strength E_bd = {p['E_bd'] / 1e6:.6g} MV/m at t = {t0:.9g} s "
                                 f"(initial voltage {v:g} V)")
        self._t, self._q, self._d, self._vel, self._ev, self._er = float(t0), q, d, vel, ev, ev
        # Acceleration from the actual forces (zero up to the bisection tolerance at rest).
        self._acc = 0.0
        self._v_prev, self._din_prev, self._dv_prev = v, d_in, dv
        self._e_in = self._e_rs = self._e_rl = self._e_conv = 0.0
        self._set_outputs_static(v, d, vel, ev, q)
        if drive == 0:
            self._acc = (self.F_el - self.F_mem + self.F_bias + f_ext) / p["mass"]
        self._initialized = True

    def step(self, t: float, h: float, v: float, d_in: float = 0.0, dv: float = 0.0,
             F_ext: float = 0.0) -> None:
        """Advance from t to t + h with the inputs received at t (see the module docstring)."""
        # Validation first, all before any state is touched.  The cheap inline tests keep the
        # good path fast; the shared helpers raise the project's messages.
        if not (0.0 < h < _INF) or t - t != 0.0:
            check_step(t, h)
        if v - v != 0.0:  # NaN or +-inf
            check_finite("v", v, t)
        if d_in - d_in != 0.0:
            check_finite("d_in", d_in, t)
        if dv - dv != 0.0:
            check_finite("dv", dv, t)
        if F_ext - F_ext != 0.0:
            check_finite("F_ext", F_ext, t)
        if not self._initialized:
            raise StepError("step() called before initialize()")
        tc = self._t
        if abs(t - tc) > TIME_TOL_STEP * h + TIME_TOL_TIME * abs(tc):
            check_step(t, h, now=tc, core="plant")

        (iw2, c0, g_l, tau_l, ra, re2, bh, br, lp2, lp4i, a1, a2, bv, k_l, x_l,
         k_n2, l_n, a_n2, x_n, it02, ebd2, cdamp, im_) = self._k
        hk = self._hk if h == self._hcache else self._per_h(h)
        hh, h6, dech, dec, hm, idamp, derh, der = hk
        drive = self._drive

        d0 = self._d
        ev0 = self._ev
        er0 = self._er
        q0 = self._q
        v0 = self._v_prev

        # ---- mechanics, first half: velocity Verlet kick with the force at t, then drift ----
        if drive == 0:
            velh = self._vel + hh * self._acc
            d1 = d0 + h * velh
            dm = 0.5 * (d0 + d1)
        elif drive == 1:
            dm = self.stage_position(t + hh)[0]
            d1, vel1 = self.stage_position(t + h)
        else:
            din0 = self._din_prev
            dm = 0.5 * (din0 + d_in)
            d1 = d_in
            vel1 = (d_in - din0) / h
        em = dm * dm * iw2                      # radial strain e = s - 1 at the midpoint
        sm = 1.0 + em
        xrm = (em - er0) * derh                 # electrode strain lag e - e_r at t + h/2 (exact
        #                                         relaxation for the frozen midpoint strain)
        if self._nonideal:
            cf = self.capacitance_factor(t + hh, self.v_C)
            da, db = self.drift_terms(t + hh)
            cm = c0 * cf * (sm * da + db * em + self._cx * (em - ev0) * dech)
        else:
            cm = c0 * sm
        icm = 1.0 / cm
        rsm = ra + re2 * sm * (1.0 + (bh + br * xrm) * xrm)
        gs = 1.0 / rsm

        # ---- electrical: exact solution of (3) for frozen midpoint coefficients ----
        a = g_l + gs * icm
        if self._hold:
            # cubic Hermite v(s) = v0 + dv0 s + k2 s^2 + k3 s^3 through (v0, dv0), (v, dv):
            # dq/ds = -a q + gs v(s) has the particular cubic p0 + p1 s + p2 s^2 + p3 s^3.
            dv0 = self._dv_prev
            k2 = (3.0 * (v - v0) / h - 2.0 * dv0 - dv) / h
            k3 = (2.0 * (v0 - v) / h + dv0 + dv) / (h * h)
            ia = 1.0 / a
            p3 = gs * k3 * ia
            p2 = (gs * k2 - 3.0 * p3) * ia
            p1 = (gs * dv0 - 2.0 * p2) * ia
            p0 = (gs * v0 - p1) * ia
            eh = math.exp(-a * hh)
            dq0 = q0 - p0
            qm = p0 + hh * (p1 + hh * (p2 + hh * p3)) + dq0 * eh
            q1 = p0 + h * (p1 + h * (p2 + h * p3)) + dq0 * eh * eh
            vm = 0.5 * (v0 + v) + 0.125 * h * (dv0 - dv)
        else:
            # first-order hold: dq/dt = -a q + gs (v0 + kv s)  =>  q(s) = al + be s + (q0 - al) e^(-a s)
            be = gs * (v - v0) / (h * a)
            al = (gs * v0 - be) / a
            eh = math.exp(-a * hh)
            dq0 = q0 - al
            qm = al + be * hh + dq0 * eh
            q1 = al + be * h + dq0 * eh * eh
            vm = 0.5 * (v0 + v)
        ev1 = em - (em - ev0) * dec
        er1 = em - (em - er0) * der

        # ---- state at t + h: true coefficients at d(t + h) ----
        e1 = d1 * d1 * iw2
        s1 = 1.0 + e1
        if self._nonideal:
            cf1 = self.capacitance_factor(t + h, self.v_C)
            da, db = self.drift_terms(t + h)
            c1 = c0 * cf1 * (s1 * da + db * e1 + self._cx * (e1 - ev1))
            cf1 *= da + db                      # dC/dd = c0 cf (da + db) 2 d / w^2 for F_el
        else:
            cf1 = 1.0
            c1 = c0 * s1
        vc1 = q1 / c1
        e2 = vc1 * vc1 * s1 * it02              # E^2 = (v_C lam / t0)^2: no sqrt before the guard
        if e2 > ebd2:
            raise BreakdownError(
                f"electric field E = {math.sqrt(e2) / 1e6:.6g} MV/m exceeds the breakdown strength "
                f"E_bd = {math.sqrt(ebd2) / 1e6:.6g} MV/m at t = {t + h:.9g} s "
                f"(v_C = {vc1:.6g} V, thickness {math.sqrt(1.0 / (it02 * s1)) * 1e6:.5g} um); "
                f"step refused")
        x1 = e1 - ev1
        xr1 = e1 - er1
        rs1 = ra + re2 * s1 * (1.0 + (bh + br * xr1) * xr1)

        # Forces at t + h, inlined from membrane.py / springs.py (a function call per term would
        # cost more than the arithmetic): Yeoh + overstress, LBS + NBS, co-energy F_el.
        f_mem = (d1 * (a1 + a2 * (lp2 * s1 + lp2 + lp4i / s1 - 3.0)) * (lp2 - lp4i / (s1 * s1))
                 + bv * d1 * x1)
        xn = d1 - x_n
        f_bias = -(k_l * (d1 - x_l) + k_n2 * xn * (1.0 - l_n / math.sqrt(a_n2 + xn * xn)))
        f_el = vc1 * vc1 * c0 * cf1 * d1 * iw2
        if drive == 0:
            # second kick; the damping force is taken at t + h implicitly (solved for vel1).
            f_net = f_el - f_mem + f_bias
            if F_ext:  # skipped at 0 so that the unloaded numbers stay bit for bit (a -0.0 sum)
                f_net += F_ext
            vel1 = (velh + hm * f_net) * idamp
            acc1 = (f_net - cdamp * vel1) * im_
        else:
            acc1 = 0.0

        # ---- energies: Simpson with the step's frozen coefficients (q is exponential + linear,
        # so Simpson is accurate to ~1e-6 per step here).  The conversion is the work of C
        # changing at constant q between the frozen C_m and the end values, which is what the
        # midpoint splitting does, so in = stored + dissipated + converted up to quadrature.
        vc0 = q0 * icm
        vcm = qm * icm
        vce = q1 * icm
        i0 = (v0 - vc0) * gs
        im = (vm - vcm) * gs
        ie = (v - vce) * gs
        e_in = self._e_in + h6 * (v0 * i0 + 4.0 * vm * im + v * ie)
        e_rs = self._e_rs + h6 * rsm * (i0 * i0 + 4.0 * im * im + ie * ie)
        e_rl = self._e_rl + h6 * (vc0 * vc0 + 4.0 * vcm * vcm + vce * vce) * cm * g_l
        e_cv = self._e_conv + 0.5 * (q1 * q1 * (icm - 1.0 / c1) + q0 * q0 * (1.0 / self.C - icm))

        # ---- commit (nothing above has touched the state) ----
        self._t = t + h
        self._q = q1
        self._d = d1
        self._vel = vel1
        self._acc = acc1
        self._ev = ev1
        self._er = er1
        self._v_prev = v
        self._dv_prev = dv
        self._din_prev = d_in
        self._e_in = e_in
        self._e_rs = e_rs
        self._e_rl = e_rl
        self._e_conv = e_cv
        self.v_dea = v
        self.i = (v - vc1) / rs1
        self.d = d1
        self.C = c1
        self.Rs = rs1
        self.Rl = tau_l / c1
        self.v_C = vc1
        self.q = q1
        self.velocity = vel1
        self.E_field = math.sqrt(e2)
        self.F_el = f_el
        self.F_mem = f_mem
        self.F_bias = f_bias
        self.energy_in = e_in
        self.energy_stored = 0.5 * q1 * vc1
        self.energy_dissipated = e_rs + e_rl
        self.energy_converted = e_cv

    def get_state(self) -> dict:
        """All evolving state and the outputs, JSON-serialisable."""
        if not self._initialized:
            raise StepError("get_state() called before initialize()")
        return {key: getattr(self, key) for key in _STATE_KEYS}

    def set_state(self, state: dict) -> None:
        """Exact restore of :meth:`get_state`."""
        missing = [key for key in _STATE_KEYS if key not in state]
        if missing:
            raise StepError(f"state lacks {', '.join(missing)}")
        for key in _STATE_KEYS:
            setattr(self, key, float(state[key]))
        self._initialized = True
