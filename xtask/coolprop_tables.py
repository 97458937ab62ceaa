"""Property tables at 1 atm from CoolProp, for pfem (cargo xtask coolprop-tables).

Usage: python3 coolprop_tables.py FLUID...   prints, for each fluid, a line `== FLUID` and its
CSV table. The tables are committed under core/tables/ and a test regenerates them with the
same CoolProp version to catch stale ones. Liquids at 20 C run from the triple (or melting)
point to just below boiling; gases from just above boiling (or the triple point) to 1500 K.
"""
import sys
import CoolProp
from CoolProp.CoolProp import PropsSI

P = 101325.0
KEYS = [("density_kg_m3", "Dmass"), ("viscosity_Pa_s", "V"), ("conductivity_W_mK", "L"),
        ("heat_capacity_J_kgK", "Cpmass"), ("thermal_expansion_1_K", "isobaric_expansion_coefficient")]


def temperatures(fluid):
    t_min = PropsSI("Tmin", fluid)
    t_max = min(PropsSI("Tmax", fluid), 1500.0)
    try:
        t_boil = PropsSI("T", "P", P, "Q", 0, fluid)
    except ValueError:
        t_boil = None
    liquid = t_boil is not None and t_boil > 293.15
    if liquid:
        lo, hi, step = int(t_min) + 1, int(t_boil - 0.5), 1
    else:
        lo = int(max(t_min, t_boil or t_min)) + 5
        hi, step = int(t_max), 10 if t_max - lo > 300 else 1
        lo = lo + (-lo) % step
    return list(range(lo, hi + 1, step)), ("liquid" if liquid else "gas")


def table(fluid):
    ts, phase = temperatures(fluid)
    out = [f"# {fluid} ({phase}) at p = {P:.0f} Pa, from CoolProp {CoolProp.__version__}",
           "temperature_K," + ",".join(k for k, _ in KEYS)]
    for t in ts:
        out.append(f"{t}," + ",".join("%.10g" % PropsSI(key, "T", float(t), "P", P, fluid) for _, key in KEYS))
    return "\n".join(out) + "\n"


for f in sys.argv[1:]:
    sys.stdout.write(f"== {f}\n")
    sys.stdout.write(table(f))
