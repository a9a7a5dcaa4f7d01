"""SI units used in the model descriptions, as FMI 2.0 BaseUnit exponents.

Every unit a variable declares must be listed here; the builder writes the
``UnitDefinitions`` element from this table (``fmpy validate`` and other checkers
want a definition for each unit used).
"""

# name: (exponents of kg, m, s, A, K, mol, cd, rad; factor)
UNITS = {
    "s": dict(s=1),
    "Hz": dict(s=-1),
    "m": dict(m=1),
    "m/s": dict(m=1, s=-1),
    "m2": dict(m=2),
    "kg": dict(kg=1),
    "N": dict(kg=1, m=1, s=-2),
    "N/m": dict(kg=1, s=-2),
    "N/m3": dict(kg=1, m=-2, s=-2),
    "N2": dict(kg=2, m=2, s=-4),
    "N.s/m": dict(kg=1, s=-1),
    "Pa": dict(kg=1, m=-1, s=-2),
    "Pa.s": dict(kg=1, m=-1, s=-1),
    "J": dict(kg=1, m=2, s=-2),
    "W": dict(kg=1, m=2, s=-3),
    "V": dict(kg=1, m=2, s=-3, A=-1),
    "V/m": dict(kg=1, m=1, s=-3, A=-1),
    "V/s": dict(kg=1, m=2, s=-4, A=-1),
    "1/V2": dict(kg=-2, m=-4, s=6, A=2),
    "1/s": dict(s=-1),
    "A": dict(A=1),
    "C": dict(s=1, A=1),
    "F": dict(kg=-1, m=-2, s=4, A=2),
    "F/m": dict(kg=-1, m=-3, s=4, A=2),
    "Ohm": dict(kg=1, m=2, s=-3, A=-2),
    "Ohm.m": dict(kg=1, m=3, s=-3, A=-2),
    "rad": dict(rad=1),
    "K": dict(K=1),
}
