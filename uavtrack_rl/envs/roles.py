"""The UAVs' names by role, in the native agent order: ``"active"`` (transmits; power and move) then
``"passive_0"`` .. ``"passive_{M-1}"`` (receive; move). The PettingZoo adapter's agents and the
exported models' files use them."""

from __future__ import annotations

ACTIVE = "active"

__all__ = ["ACTIVE", "agent_names"]


def agent_names(n_passive: int) -> list[str]:
    """``["active", "passive_0", ..., "passive_{n_passive-1}"]``: the native agent order."""
    return [ACTIVE] + [f"passive_{i}" for i in range(n_passive)]
