"""Plain value types that cross the wire, shared by the protocol core and the experiments."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

Cell = tuple[int, int]


@dataclass(frozen=True)
class Offer:
    """One answer to a help request, as the selection rules need it."""

    helper_id: str
    can_help: bool
    tau_help: int = 0
    tau_new: int = 0
    helper_cell: Cell | None = None
    distance_to_conflict: int | None = None
    request_id: str = ""
    arrival: int = 0              # arrival order at the requester, 0 = first
    received_at: float = 0.0
    decline_reason: str = ""
    attempt: int = 0              # the request attempt this offer answers
    solve_seconds: float = 0.0    # the helper's planning time (the paper's "first" strategy)
    plan: tuple[Cell, ...] = field(default=(), compare=False, repr=False)  # X_new, if sent
    payload: Any = field(default=None, compare=False, repr=False)  # the node's message

    @property
    def cost(self) -> int:
        """The paper's price of an offer: requester wait plus helper delay."""
        return int(self.tau_help) + int(self.tau_new)
