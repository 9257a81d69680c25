"""The true hip height and ground force of a campaign, span by span, and the
sensor streams read from them.

A campaign (:mod:`legdrop_sim.campaign`, :mod:`legdrop_sim.damper_campaign`)
lays its motions end to end on a :class:`Timeline`: holds, falls, hand
motions. :func:`read_streams` samples it through the config's sensor models
as the encoder node and the force bridge publish (N x 4 tables).

No ROS here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from legdrop_sim.config import SimConfig
from legdrop_sim.sensors import EncoderSampler

Signal = Callable[[np.ndarray], np.ndarray]


class TimelineError(ValueError):
    """A timeline used in a way it cannot be (empty, or spans with a gap)."""


@dataclass
class Span:
    """[t0, t1] of a timeline: the true hip height and ground force there."""

    t0: float
    t1: float
    hip: Signal
    force: Signal


def hold(t0: float, t1: float, hip: float, force: float) -> Span:
    """A span where nothing moves: the hip at ``hip`` (m), the plate at ``force`` (N)."""
    return Span(t0, t1, lambda t: np.full(len(t), hip), lambda t: np.full(len(t), force))


class Timeline:
    """The true hip height and ground force of a campaign, piece by piece in time."""

    def __init__(self) -> None:
        self._spans: list[Span] = []
        self._starts = np.empty(0)

    def add(self, span: Span) -> None:
        if self._spans and abs(span.t0 - self._spans[-1].t1) > 1e-9:
            raise TimelineError("internal: the timeline has a gap")
        if span.t1 > span.t0:
            self._spans.append(span)
            self._starts = np.array([s.t0 for s in self._spans])

    @property
    def end_s(self) -> float:
        return self._spans[-1].t1 if self._spans else 0.0

    def _eval(self, t: np.ndarray | float, which: str) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.empty(len(t))
        if not self._spans:
            raise TimelineError("the timeline is empty")
        idx = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, len(self._spans) - 1)
        for k in np.unique(idx):
            mask = idx == k
            span = self._spans[k]
            tt = np.clip(t[mask], span.t0, span.t1)
            out[mask] = getattr(span, which)(tt)
        return out

    def hip_height(self, t: np.ndarray | float) -> np.ndarray:
        return self._eval(t, "hip")

    def ground_force(self, t: np.ndarray | float) -> np.ndarray:
        return self._eval(t, "force")


def read_streams(
    timeline: Timeline,
    config: SimConfig,
    encoder: EncoderSampler,
    force_rng: np.random.Generator,
    *,
    until_s: float,
    first: tuple[int, int] = (0, 0),
) -> tuple[np.ndarray, np.ndarray]:
    """(encoder rows, force rows) as the nodes publish them (N x 4: index,
    stamp_s from 0, value, flags): sample i of a stream is taken at i / rate,
    from index ``first`` (encoder, force) up to the last taken before
    ``until_s``, read by the config's sensor models."""
    out = []
    streams = (("encoder", config.encoder_rate_hz), ("force", config.force_rate_hz))
    for (stream, rate), start in zip(streams, first, strict=True):
        stop = max(start, math.ceil(until_s * rate - 1e-9))
        index = np.arange(start, stop, dtype=np.int64)
        t = index / rate
        if stream == "encoder":
            value, flags = encoder.read(timeline.hip_height, t)
        else:
            value, flags = config.force.read(timeline.ground_force(t), force_rng)
        table = np.empty((len(index), 4))
        table[:, 0], table[:, 1], table[:, 2], table[:, 3] = index, t, value, flags
        out.append(table)
    return out[0], out[1]
