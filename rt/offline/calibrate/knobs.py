"""The calibration parameters ("knobs"): the uncertain sub-models of thesis Table 33 as multipliers of the
parameter set's values, with their bounds and the manoeuvres that inform them.

A knob is fitted as a multiplier x of its base values (x = 1: the parameter set as given), so that every
knob has the same scale; the overlay `beips calibrate` writes carries the scaled parameter values.

Bounds: the lower bound is the parameter schema's (rt.base.params.check_value: a positive magnitude stays
> 0, here >= 1 % of the base), the upper one is physics where there is one (a thrust deduction t < 1) and
otherwise a factor of ten either way (assumption: a calibration that wants more says the model is wrong,
not the parameter).
"""
from __future__ import annotations

from dataclasses import dataclass

GROUPS = ("damping", "thrust_deduction", "resistance", "mass", "added_mass", "hotel")


@dataclass(frozen=True)
class Knob:
    name: str                  # what the report calls it (a dotted parameter or a scale's name)
    group: str                 # the --fit group it belongs to
    keys: tuple                # the dotted parameters it scales together
    lo: float                  # bounds of the multiplier
    hi: float
    bound_source: str
    dynamics: bool             # needs the vessel dynamics (1-DOF hull) to act on the comparison
    learnt_from: str           # the manoeuvres whose data determine it (docs/calibration.md)
    text: str


def _damping(model: str) -> list[Knob]:
    lin = Knob("drivetrain.b_linear", "damping", ("drivetrain.b_linear",), 0.01, 10.0,
               "> 0 (schema); at most 10x (assumption)", False,
               "transit at several shaft speeds (the b w^2 term grows with speed)",
               "linear gearbox damping coefficient b (thesis Table 6: 16.6 N m/(rad/s))")
    out = [lin]
    if model == "revised":
        out.append(Knob("drivetrain.p_damping_min", "damping", ("drivetrain.p_damping_min",), 0.01, 10.0,
                        "> 0 (schema); at most 10x (assumption)", False,
                        "berth and idle stretches (the floor acts below ~41 % of rated speed)",
                        "revised damping's power floor (thesis ch. 7.2.1: 28 kW)"))
    elif model == "coulomb":
        out.append(Knob("drivetrain.t_coulomb", "damping", ("drivetrain.t_coulomb",), 0.01, 10.0,
                        "> 0 (schema); at most 10x (assumption)", False,
                        "berth and idle stretches against transit (a constant torque next to b w)",
                        "Coulomb friction torque of the linear + Coulomb model (thesis ch. 7.4.2.1)"))
    return out


def knobs_for(groups, damping_model: str, params) -> list[Knob]:
    """The knobs of the requested --fit groups, in GROUPS order."""
    t_max = float(params.hull.t_max)
    table = {
        "damping": _damping(damping_model),
        "thrust_deduction": [Knob("thrust_deduction_scale", "thrust_deduction",
                                  ("hull.t_poly", "hull.t_min", "hull.t_max"), 0.01, 0.95 / t_max,
                                  f"> 0 (schema); t(u) x scale < 0.95 (a thrust deduction below 1: "
                                  f"at most {0.95 / t_max:.2f} with t_max {t_max:g})", True,
                                  "steady transit (thrust against resistance) next to acceleration",
                                  "scale of the thrust deduction t(u) (thesis ch. 4.1.5, Table 33: 'incomplete "
                                  "dataset, large scatter')")],
        "resistance": [Knob("resistance_scale", "resistance", ("hull.Xu", "hull.CT_max", "hull.Cx"), 0.1, 10.0,
                            "> 0 (schema); a factor of ten either way (assumption)", True,
                            "steady transit at more than one speed, coasting and crash stops (thrust reversed: "
                            "no thrust deduction)",
                            "scale of the surge resistance R(u) (eq. 4-2; Table 33: 'surge CFD under-predicts')")],
        "mass": [Knob("hull.mass", "mass", ("hull.mass",), 0.1, 10.0,
                      "> 0 (schema); a factor of ten either way (assumption)", True,
                      "accelerations and decelerations: leaving and approaching the berth, crash stops",
                      "displacement mass (thesis Table 7; Table 33: 'over-estimate of mass and inertia'); the "
                      "Soding added mass follows it")],
        "added_mass": [Knob("hull.soding_A11", "added_mass", ("hull.soding_A11",), 0.01, 10.0,
                            "> 0 (schema); a factor of ten either way (assumption)", True,
                            "accelerations, and only together with a known mass (surge sees m + A11)",
                            "surge added-mass coefficient (Soding, PARAMETERS.md s.2)")],
        "hotel": [Knob("hotel.p_mean", "hotel", ("hotel.p_mean",), 0.01, 10.0,
                       "> 0 (schema); a factor of ten either way (assumption)", False,
                       "the logged AC load (ElecPower_Signals) of every phase",
                       "mean hotel load used where no electrical load is logged (thesis ch. 6.2: 11.6 kW)")],
    }
    return [k for g in GROUPS if g in groups for k in table[g]]


def changes(params, knobs, x) -> dict:
    """The dotted parameter values of multipliers x (lists scaled element by element)."""
    out = {}
    for k, v in zip(knobs, x):
        for key in k.keys:
            sec, _, name = key.partition(".")
            base = getattr(params, sec).get(name)
            out[key] = [float(b) * float(v) for b in base] if isinstance(base, list) else float(base) * float(v)
    return out
