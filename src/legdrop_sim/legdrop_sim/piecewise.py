"""Piecewise integration: an ODE solved phase by phase, each phase ending on an event.

The bench models (the paper's drop, the two-body fall, the damper alone)
have right-hand sides that switch (contact, the knee's stop, the friction
band, the damper's cable going slack). Each is integrated with solve_ivp as
a sequence of :class:`Phase` records, one per smooth piece, ended by a
terminal :class:`Event`, so that every switch lies on a phase boundary and
the integrator never steps across a kink. :class:`Phases` evaluates the
dense solutions of such a sequence at any times.

No ROS here.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy.integrate import solve_ivp

StateFunction = Callable[[float, np.ndarray], Any]


class IntegrationError(ValueError):
    """solve_ivp failed in a phase (the message is the integrator's)."""


@dataclass(frozen=True)
class Event:
    """A zero crossing of ``fn(t, state)`` that solve_ivp watches.

    ``direction`` as solve_ivp's (-1: falling through zero, +1: rising, 0:
    both); a ``terminal`` event ends the phase.
    """

    name: str
    fn: Callable[[float, np.ndarray], float]
    direction: float = 0.0
    terminal: bool = True

    def for_solve_ivp(self) -> Callable[[float, np.ndarray], float]:
        fn = self.fn

        def event(t: float, s: np.ndarray) -> float:
            return fn(t, s)

        event.direction = self.direction  # type: ignore[attr-defined]
        event.terminal = self.terminal  # type: ignore[attr-defined]
        return event


@dataclass(frozen=True)
class Crossing:
    """A non-terminal event met inside a phase: its name, time and state."""

    name: str
    t: float
    state: np.ndarray


@dataclass(frozen=True)
class PhaseRun:
    """What :func:`integrate_phase` gives: the end of the phase, which terminal
    event ended it (None: the time limit), the non-terminal crossings met on
    the way (in the order of the events, then of time), and the solution
    (``sol.sol`` is the dense output when it was asked for)."""

    sol: Any  # scipy OdeResult
    fired: str | None
    crossings: list[Crossing]

    @property
    def t_end(self) -> float:
        return float(self.sol.t[-1])

    @property
    def y_end(self) -> np.ndarray:
        return np.array(self.sol.y[:, -1], dtype=np.float64)

    @property
    def dense(self) -> Any:
        return self.sol.sol

    def crossed(self, name: str) -> list[Crossing]:
        return [c for c in self.crossings if c.name == name]


def integrate_phase(
    rhs: StateFunction,
    t0: float,
    t_stop: float,
    y0: Sequence[float] | np.ndarray,
    events: Sequence[Event] = (),
    **options: Any,
) -> PhaseRun:
    """Integrate ``rhs`` from ``t0`` until a terminal event or ``t_stop``.

    ``options`` go to solve_ivp (method, rtol, atol, max_step, dense_output,
    first_step). Raises :class:`IntegrationError` if the integrator fails.
    """
    sol = solve_ivp(
        rhs, (t0, t_stop), y0, events=[e.for_solve_ivp() for e in events] or None, **options
    )
    if sol.status < 0:
        raise IntegrationError(sol.message)
    fired = None
    crossings: list[Crossing] = []
    if events:
        for event, times, states in zip(events, sol.t_events, sol.y_events, strict=True):
            if event.terminal:
                # a terminal event stops the integration at its first crossing:
                # the one with an entry is the one that ended the phase
                if sol.status == 1 and len(times):
                    fired = event.name
            else:
                crossings.extend(
                    Crossing(event.name, float(te), np.array(se, dtype=np.float64))
                    for te, se in zip(times, states, strict=True)
                )
    return PhaseRun(sol, fired, crossings)


@dataclass(frozen=True)
class Phase:
    """One smooth piece of a piecewise solution: [t0, t1], its dense solution
    (a callable of times, states in rows; None where the owner computes the
    piece in closed form), and what kind of piece it is (owner-defined)."""

    t0: float
    t1: float
    sol: Any
    kind: Any = None


class Phases(Sequence[Phase]):
    """A time-ordered sequence of contiguous phases, evaluated at any times.

    ``boundary`` says which phase a time exactly on a boundary belongs to:
    ``"earlier"`` the phase that ends there, ``"later"`` the one that starts
    there. Times outside the span belong to the first or last phase.
    """

    def __init__(
        self, phases: Sequence[Phase], boundary: Literal["earlier", "later"] = "earlier"
    ) -> None:
        if not phases:
            raise ValueError("a piecewise solution needs at least one phase")
        self._phases = list(phases)
        self.boundary = boundary
        self._ends = np.array([p.t1 for p in self._phases])
        self._starts = np.array([p.t0 for p in self._phases])

    def __len__(self) -> int:
        return len(self._phases)

    def __getitem__(self, k: Any) -> Any:
        return self._phases[k]

    def __iter__(self) -> Iterator[Phase]:
        return iter(self._phases)

    @property
    def t0(self) -> float:
        return self._phases[0].t0

    @property
    def t1(self) -> float:
        return self._phases[-1].t1

    def index(self, t: np.ndarray) -> np.ndarray:
        """Index of the phase each of the times ``t`` belongs to."""
        last = len(self._phases) - 1
        if self.boundary == "earlier":
            return np.minimum(np.searchsorted(self._ends, t, side="left"), last)
        return np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, last)

    def groups(self, t: np.ndarray) -> Iterator[tuple[Phase, np.ndarray]]:
        """(phase, mask of ``t`` in it) for each phase that holds some of ``t``."""
        idx = self.index(t)
        for k in np.unique(idx):
            yield self._phases[k], idx == k
