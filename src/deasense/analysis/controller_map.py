"""Generate :mod:`deasense.core.controller.static_map` from the plant core's statics.

The position controller's feedforward is the static equilibrium voltage of the plant's
defaults along the stroke, ``v_eq(d)``: the voltage at which the net static force on the
relaxed membrane (:func:`deasense.core.plant.plant.static_net_force`: electrostatic force
through the DC divider, Yeoh membrane, LBS, NBS) vanishes at the stroke ``d``.  The force
is increasing in ``v`` at every ``d``, so ``v_eq`` is a function of ``d`` over the whole
stroke, including the NBS's unstable branch; it is its inverse ``d(v)`` that is triple
valued between the fold voltages (the quasi-static jumps of the open loop).  Beside it the
table holds the actuator gain ``b(d) = dF_el / d(v^2)`` [N/V^2] (the electrostatic force is
exactly quadratic in ``v`` at fixed ``d``) that turns the controller's force command into a
voltage, and the two folds (stroke and voltage at the ends of the stable branches).

    python studies/controller_map.py           # print the module text
    python studies/controller_map.py --write   # rewrite static_map.py

``tests/core/test_controller.py`` regenerates the table and requires the shipped module
to be identical, and checks it against ``quasi_static_sweep`` of the plant.
"""
from __future__ import annotations

from pathlib import Path

from ..core.params import resolve
from ..core.plant.plant import PARAMETERS, derived_constants, static_net_force

#: stroke grid of the table [m]: 2.35 .. 5.75 mm (rest at 0 V: 2.31 mm; 5.73 mm at 2.5 kV)
D0, DD, N = 2.35e-3, 0.05e-3, 69

TARGET = Path(__file__).resolve().parents[1] / "core" / "controller" / "static_map.py"


def _plant():
    p = resolve(PARAMETERS, {})
    return p, derived_constants(p)


def equilibrium_voltage(d: float, p=None, k=None) -> float:
    """Voltage [V] that holds the relaxed membrane in static equilibrium at stroke d
    (0 where the bias springs alone already push it beyond d)."""
    if p is None:
        p, k = _plant()
    if static_net_force(p, d, 0.0, k) >= 0.0:
        return 0.0
    lo, hi = 0.0, 1000.0
    while static_net_force(p, d, hi, k) < 0.0:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if static_net_force(p, d, mid, k) > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def actuator_gain(d: float, p=None, k=None) -> float:
    """b(d) = dF / d(v^2) [N/V^2] at stroke d (the force is quadratic in v)."""
    if p is None:
        p, k = _plant()
    v = 1000.0
    return (static_net_force(p, d, v, k) - static_net_force(p, d, 0.0, k)) / (v * v)


def _extremum(f, a, b, maximum):
    """Golden-section search of the extremum of f on [a, b]."""
    g = (5 ** 0.5 - 1) / 2
    sign = -1.0 if maximum else 1.0
    c, e = b - g * (b - a), a + g * (b - a)
    fc, fe = sign * f(c), sign * f(e)
    for _ in range(80):
        if fc < fe:
            b, e, fe = e, c, fc
            c = b - g * (b - a)
            fc = sign * f(c)
        else:
            a, c, fc = c, e, fe
            e = a + g * (b - a)
            fe = sign * f(e)
    x = 0.5 * (a + b)
    return x, f(x)


def table():
    """Everything the module holds: grid, v_eq and b on it, the folds."""
    p, k = _plant()
    grid = [D0 + i * DD for i in range(N)]
    v_eq = [equilibrium_voltage(d, p, k) for d in grid]
    gain = [actuator_gain(d, p, k) for d in grid]
    veq = lambda d: equilibrium_voltage(d, p, k)  # noqa: E731
    d_up, v_up = _extremum(veq, 2.6e-3, 3.6e-3, maximum=True)     # end of the lower branch
    d_down, v_down = _extremum(veq, 3.8e-3, 5.0e-3, maximum=False)  # end of the upper branch
    return {"grid": grid, "v_eq": v_eq, "gain": gain, "d_fold_up": d_up, "v_fold_up": v_up,
            "d_fold_down": d_down, "v_fold_down": v_down}


def module_text() -> str:
    """Source text of ``core/controller/static_map.py``, generated from the plant's defaults."""
    t = table()
    rows = lambda xs: "".join(f"    {x!r},\n" for x in xs)  # noqa: E731
    return f'''"""Static voltage-stroke map of the plant's defaults (generated, do not edit).

Written by ``python studies/controller_map.py --write`` from
``deasense.core.plant.plant.static_net_force`` with the plant's default parameters;
``tests/core/test_controller.py`` regenerates it and requires this file to be identical.

``V_EQ[i]``: static equilibrium voltage [V] at the stroke ``D0 + i DD`` [m];
``GAIN[i]``: actuator gain dF/d(v^2) [N/V^2] there.  The lower stable branch ends at
``D_FOLD_UP`` (voltage ``V_FOLD_UP``: the open loop jumps up there), the upper one at
``D_FOLD_DOWN`` (``V_FOLD_DOWN``: it jumps down); between them the equilibrium is unstable.
"""

D0 = {D0!r}
DD = {DD!r}
N = {N!r}

D_FOLD_UP = {t["d_fold_up"]!r}
V_FOLD_UP = {t["v_fold_up"]!r}
D_FOLD_DOWN = {t["d_fold_down"]!r}
V_FOLD_DOWN = {t["v_fold_down"]!r}

V_EQ = (
{rows(t["v_eq"])})

GAIN = (
{rows(t["gain"])})
'''
