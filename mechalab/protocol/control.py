"""The one shape of a controller: ``init(p) -> state``, ``step(state, obs, ref, dt) -> (state, command)``.

A law is an object holding only frozen gains and tuning; everything that changes while it runs
(integrators, parameter estimates, filter memories, diagnostic counters) is its *state*, a value
the caller keeps and hands back at the next period. So a law can be stepped from any point (a
test, a replay, a sweep), two runs never share memory through it, and what it remembers is
visible in one place. ``obs`` is what the law measures (an estimate of the plant's state), ``ref``
what it follows (a reference model's state and input, a task), ``command`` what it sends to the
actuators. The core types of each rig fill these in; the nodes translate wire messages to them.
"""

from __future__ import annotations

from typing import Protocol, TypeVar, runtime_checkable

__all__ = ["Controller"]

P_contra = TypeVar("P_contra", contravariant=True)
S = TypeVar("S")
O_contra = TypeVar("O_contra", contravariant=True)
R_contra = TypeVar("R_contra", contravariant=True)
C_co = TypeVar("C_co", covariant=True)


@runtime_checkable
class Controller(Protocol[P_contra, S, O_contra, R_contra, C_co]):
    """What every law of the lab offers (structural: a class needs only the two methods)."""

    def init(self, p: P_contra) -> S:
        """The law's state at the start, from what it is given to start with (e.g. parameter estimates)."""
        ...

    def step(self, state: S, obs: O_contra, ref: R_contra, dt: float) -> tuple[S, C_co]:
        """One control period: the state after it and the command to apply over it."""
        ...
