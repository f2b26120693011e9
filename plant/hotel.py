"""Hotel (AC auxiliary) load and the DC/AC islanding converter (thesis ch. 5.2.5, ch. 6.2).

HotelLoad: AC power demand from a profile: a constant (Tables 23-24 low 10 kW / high 35 kW, ch. 6.2 mean
11.6 kW) or a time series with linear interpolation, optionally periodic.  The measured profiles of the
thesis (Fig. 100) are figures only; [hotel] synth_t/synth_p is a stated synthetic 'high' profile.
The profile time is internal state advanced by dt (no clocks).

IslandingConverter: unidirectional DC/AC converter with a constant 93 % efficiency (ch. 5.2.5: "as a first
approximation, the converter will be assumed to have a constant conversion efficiency of 93 %"):
p_dc = p_ac / eta, p_loss = p_dc - p_ac; the DC current is p_dc / v_bus.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass


@dataclass(slots=True)
class HotelLoadIn:
    scale: float = 1.0       # multiplier on the profile (e.g. winter heating), dimensionless


@dataclass(slots=True)
class HotelLoadOut:
    p_ac: float = 0.0        # AC hotel demand [W]
    t: float = 0.0           # profile time at the end of the step [s]


class HotelLoad:
    """Hotel AC demand from a constant or a piecewise-linear time series."""

    def __init__(self, t: list[float] | None = None, p: list[float] | None = None,
                 constant: float | None = None, periodic: bool = True):
        if constant is not None:
            t, p = [0.0], [float(constant)]
        if not t or len(t) != len(p):
            raise ValueError("HotelLoad needs a constant or equal-length t/p series")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError("HotelLoad profile times must be strictly increasing")
        self.t_pts = [float(x) for x in t]
        self.p_pts = [float(x) for x in p]
        self.periodic = periodic and len(self.t_pts) > 1
        self.period = self.t_pts[-1] - self.t_pts[0]
        self.t = 0.0
        self.out = HotelLoadOut(self.at(0.0), 0.0)

    @classmethod
    def from_params(cls, p_hotel, profile: str | None = None, periodic: bool = True) -> "HotelLoad":
        """profile: 'low' | 'high' | 'mean' | 'synthetic' (default [hotel] profile_default)."""
        profile = profile or str(p_hotel.profile_default)
        if profile == "synthetic":
            return cls(list(p_hotel.synth_t), list(p_hotel.synth_p), periodic=periodic)
        key = {"low": "p_low", "high": "p_high", "mean": "p_mean"}.get(profile)
        if key is None:
            raise ValueError(f"unknown hotel profile '{profile}' (low, high, mean, synthetic)")
        return cls(constant=float(getattr(p_hotel, key)))

    def at(self, t: float) -> float:
        """Demand at profile time t [s] (linear interpolation; held at the ends unless periodic)."""
        tp, pp = self.t_pts, self.p_pts
        if len(tp) == 1:
            return pp[0]
        if self.periodic:
            t = tp[0] + (t - tp[0]) % self.period
        if t <= tp[0]:
            return pp[0]
        if t >= tp[-1]:
            return pp[-1]
        i = bisect.bisect_right(tp, t) - 1
        f = (t - tp[i]) / (tp[i + 1] - tp[i])
        return pp[i] + f * (pp[i + 1] - pp[i])

    def reset(self, t: float = 0.0) -> None:
        self.t = float(t)

    def step(self, dt: float, inp: HotelLoadIn) -> HotelLoadOut:
        """Advance by dt and return the demand at the middle of the step (midpoint = exact step energy
        for a piecewise-linear profile within a segment)."""
        p = self.at(self.t + 0.5 * dt) * inp.scale
        self.t += dt
        out = self.out = HotelLoadOut(p, self.t)
        return out


@dataclass(slots=True)
class IslandingIn:
    p_ac: float = 0.0        # AC power demanded by the hotel load [W] (>= 0; unidirectional)
    v_bus: float = 750.0     # DC bus voltage [V] (for the DC current)


@dataclass(slots=True)
class IslandingOut:
    p_dc: float = 0.0        # DC power drawn from the bus [W]
    p_loss: float = 0.0      # conversion loss [W]
    i_dc: float = 0.0        # DC current drawn from the bus [A]
    overload: bool = False   # p_ac above the converter rating (served anyway, flagged)


class IslandingConverter:
    """DC/AC islanding converter, constant efficiency (thesis ch. 5.2.5)."""

    def __init__(self, p_hotel):
        self.eta = float(p_hotel.eta_islanding)
        self.p_rated = float(p_hotel.p_islanding_rated)
        self.out = IslandingOut()

    def step(self, dt: float, inp: IslandingIn) -> IslandingOut:
        p_ac = inp.p_ac if inp.p_ac > 0.0 else 0.0
        p_dc = p_ac / self.eta
        out = self.out = IslandingOut(p_dc, p_dc - p_ac, p_dc / inp.v_bus if inp.v_bus > 0.0 else 0.0,
                                      p_ac > self.p_rated)
        return out
