"""What every kind's verdict object answers from its verdict.json data (robot, drum, thickness)."""
from __future__ import annotations

__all__ = ["VerdictView"]


class VerdictView:
    """Mixin over ``self.data`` (a verdict.json object): whether a mismatch was found, the first finding."""

    data: dict

    @property
    def mismatch(self) -> bool:
        return self.data["mismatch"]

    @property
    def top(self) -> str | None:
        f = self.data["findings"]
        return f[0]["effect"] if f else None
