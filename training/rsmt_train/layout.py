"""Feature sizes that follow from the skeleton (docs/bundle.md §3.1). No torch needed."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Layout:
    """Sizes that follow from the skeleton (bundle.md §3.1)."""

    joints: int
    pos_joints: int

    @property
    def state(self) -> int:
        return 6 * self.pos_joints + 6 * self.joints

    @property
    def offset(self) -> int:
        return 3 * self.pos_joints + 6 * self.joints

    @property
    def style_channels(self) -> int:
        return 12 * (self.joints - 1)

    @property
    def pae_channels(self) -> int:
        return 3 * self.joints

    @property
    def condition(self) -> int:
        return 6 * self.pos_joints + 3 + 6 * self.joints + 6
