"""The true figures of the simulated drops: what the model knows and a bench cannot.

:class:`ContactTruth` is one contact, touch-down to lift-off (or rest), as
a fall (:meth:`legdrop_sim.fall.Fall.first_contact`) or a slow press by
hand (:meth:`legdrop_sim.hand.HandMotion.first_contact`) gives it;
:class:`DropTruth` is one trial of a campaign: the condition, its first
contact and what followed. ``DropTruth.to_dict()`` is the truth that bags
carry as JSON (its keys are an interface).

No ROS here.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any


@dataclass(frozen=True)
class ContactTruth:
    """The true figures of one contact (from touch-down to lift-off or rest).

    Energies in joules over [touch-down, end]:
    - e_cfriction_j: dissipated by Coulomb friction (joint friction and the
      damper's Coulomb part);
    - e_viscous_j: dissipated by the viscous damper;
    - e_impact_j: dissipated in the pad and the knee stop by the unsprung foot;
    - e_dissipated_j: their sum (= the loss of mechanical energy);
    - e_loop_j: the work-loop area of the true signals, -integral F dy_hip
      (what E_effective measures); None without lift-off (no loop closes).
      It differs from e_dissipated_j by the foot's momentum seen by the
      plate (about m_foot (v_TD^2 - v_LO^2) / 2) and by the spring energy
      friction leaves in the leg at lift-off.
    """

    t_touch_down_s: float
    t_mid_stance_s: float
    t_end_s: float  # lift-off, or the time the leg came to rest
    lifted_off: bool
    touch_down_speed_mps: float
    lift_off_speed_mps: float | None
    hip_at_touch_down_m: float
    max_compression_m: float
    peak_force_n: float
    t_peak_force_s: float
    e_cfriction_j: float
    e_viscous_j: float
    e_impact_j: float
    e_loop_j: float | None

    @property
    def e_dissipated_j(self) -> float:
        return self.e_cfriction_j + self.e_viscous_j + self.e_impact_j


@dataclass(frozen=True)
class DropTruth:
    """The true figures of one drop of a campaign, from the model.

    Times are campaign seconds (stream stamps minus the campaign's t0).
    ``first_contact`` holds the first contact (touch-down to lift-off, or to
    rest when the leg did not lift off); its figures are also attributes of
    the drop by the same names, with ``t_lift_off_s`` (None without
    lift-off) and ``e_impact_loop_j`` = e_loop_j - e_cfriction_j -
    e_viscous_j, the impact term of the DESIGN.md 2 decomposition as the
    loop holds it. e_loop_j exceeds e_dissipated_j by about m_foot v_TD^2 / 2
    in a free drop (the plate feels the foot being stopped while the hip
    moves on) and by the spring energy that joint friction leaves in the
    leg at lift-off.

    Free drops: ``height_m`` is the foot clearance at release and
    ``e_total_j`` = m g height_m. Slow drops have neither (the hand does
    work); their touch-down speed is the hand's.
    """

    trial: int
    setup: str
    mode: str
    mass_kg: float
    height_m: float | None
    e_total_j: float | None
    t_start_s: float  # release (free) or the hand starting to lower the leg (slow)
    first_contact: ContactTruth
    contacts: int  # contacts until rest (bounces + 1); 1 for slow drops
    t_rest_s: float | None  # when the leg came to rest; None if caught by hand or slow
    t_end_s: float  # end of this trial's part of the timeline

    @property
    def t_touch_down_s(self) -> float:
        return self.first_contact.t_touch_down_s

    @property
    def t_mid_stance_s(self) -> float:
        return self.first_contact.t_mid_stance_s

    @property
    def t_lift_off_s(self) -> float | None:
        c = self.first_contact
        return c.t_end_s if c.lifted_off else None

    @property
    def lifted_off(self) -> bool:
        return self.first_contact.lifted_off

    @property
    def touch_down_speed_mps(self) -> float:
        return self.first_contact.touch_down_speed_mps

    @property
    def lift_off_speed_mps(self) -> float | None:
        return self.first_contact.lift_off_speed_mps

    @property
    def hip_at_touch_down_m(self) -> float:
        return self.first_contact.hip_at_touch_down_m

    @property
    def max_compression_m(self) -> float:
        return self.first_contact.max_compression_m

    @property
    def peak_force_n(self) -> float:
        return self.first_contact.peak_force_n

    @property
    def t_peak_force_s(self) -> float:
        return self.first_contact.t_peak_force_s

    @property
    def e_dissipated_j(self) -> float:
        return self.first_contact.e_dissipated_j

    @property
    def e_cfriction_j(self) -> float:
        return self.first_contact.e_cfriction_j

    @property
    def e_impact_j(self) -> float:
        return self.first_contact.e_impact_j

    @property
    def e_viscous_j(self) -> float:
        return self.first_contact.e_viscous_j

    @property
    def e_loop_j(self) -> float | None:
        return self.first_contact.e_loop_j

    @property
    def e_impact_loop_j(self) -> float | None:
        c = self.first_contact
        return None if c.e_loop_j is None else c.e_loop_j - c.e_cfriction_j - c.e_viscous_j

    def shifted(self, dt_s: float) -> DropTruth:
        """The same drop with every time moved by ``dt_s`` (onto another clock)."""
        c = self.first_contact
        contact = replace(
            c,
            t_touch_down_s=c.t_touch_down_s + dt_s,
            t_mid_stance_s=c.t_mid_stance_s + dt_s,
            t_end_s=c.t_end_s + dt_s,
            t_peak_force_s=c.t_peak_force_s + dt_s,
        )
        return replace(
            self,
            t_start_s=self.t_start_s + dt_s,
            first_contact=contact,
            t_rest_s=None if self.t_rest_s is None else self.t_rest_s + dt_s,
            t_end_s=self.t_end_s + dt_s,
        )

    def to_dict(self) -> dict[str, Any]:
        """The drop as a flat JSON object (the truth a bag carries)."""
        return {
            "trial": self.trial,
            "setup": self.setup,
            "mode": self.mode,
            "mass_kg": self.mass_kg,
            "height_m": self.height_m,
            "e_total_j": self.e_total_j,
            "t_start_s": self.t_start_s,
            **{name: getattr(self, name) for name in _CONTACT_KEYS},
            "contacts": self.contacts,
            "t_rest_s": self.t_rest_s,
            "t_end_s": self.t_end_s,
        }


#: The first contact's keys in DropTruth.to_dict(), in their order there.
_CONTACT_KEYS = (
    "t_touch_down_s", "t_mid_stance_s", "t_lift_off_s", "lifted_off", "touch_down_speed_mps",
    "lift_off_speed_mps", "hip_at_touch_down_m", "max_compression_m", "peak_force_n",
    "t_peak_force_s", "e_dissipated_j", "e_cfriction_j", "e_impact_j", "e_viscous_j", "e_loop_j",
    "e_impact_loop_j",
)  # fmt: skip
