"""The fixed layout of one transition as a flat float64 vector.

The simulator publishes each step as one `std_msgs/Float64MultiArray` whose `layout.dim`
entries label the fields (label = field name, size = field length, stride = offset of the
field in `data`), so a recorder or learner never has to pair messages. Within one task the
layout, and so the message's CDR byte size, is constant: readers can decode a whole block of
messages with numpy. See docs/interfaces.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Field order on the wire; `seq` counts transitions per simulator run so a reader can detect loss.
FIELD_ORDER = ("seq", "episode", "step", "obs", "action", "reward", "next_obs", "terminated", "truncated")
VECTOR_FIELDS = ("obs", "action", "next_obs")


@dataclass(frozen=True)
class TransitionLayout:
    obs_dim: int
    act_dim: int

    @property
    def sizes(self) -> dict[str, int]:
        return {
            "seq": 1, "episode": 1, "step": 1, "obs": self.obs_dim, "action": self.act_dim,
            "reward": 1, "next_obs": self.obs_dim, "terminated": 1, "truncated": 1,
        }

    @property
    def offsets(self) -> dict[str, int]:
        out, at = {}, 0
        for name in FIELD_ORDER:
            out[name] = at
            at += self.sizes[name]
        return out

    @property
    def width(self) -> int:
        return 2 * self.obs_dim + self.act_dim + 6

    def dims(self) -> list[tuple[str, int, int]]:
        """(label, size, offset) per field: what goes into `layout.dim`."""
        offsets = self.offsets
        return [(name, self.sizes[name], offsets[name]) for name in FIELD_ORDER]

    @classmethod
    def from_dims(cls, dims: list[tuple[str, int, int]]) -> TransitionLayout:
        """Rebuild the layout from received (label, size, offset) triples; raises ValueError."""
        sizes = {label: size for label, size, _ in dims}
        if [label for label, _, _ in dims] != list(FIELD_ORDER):
            raise ValueError(f"transition layout labels {[d[0] for d in dims]} != {list(FIELD_ORDER)}")
        layout = cls(obs_dim=sizes["obs"], act_dim=sizes["action"])
        if layout.dims() != [tuple(d) for d in dims]:
            raise ValueError(f"transition layout sizes/offsets {dims} do not match {layout.dims()}")
        return layout

    def pack(self, *, seq: int, episode: int, step: int, obs, action, reward: float, next_obs,
             terminated: bool, truncated: bool) -> np.ndarray:
        out = np.empty(self.width, dtype=np.float64)
        o = self.offsets
        out[o["seq"]], out[o["episode"]], out[o["step"]] = seq, episode, step
        out[o["obs"]:o["obs"] + self.obs_dim] = obs
        out[o["action"]:o["action"] + self.act_dim] = action
        out[o["reward"]] = reward
        out[o["next_obs"]:o["next_obs"] + self.obs_dim] = next_obs
        out[o["terminated"]], out[o["truncated"]] = float(terminated), float(truncated)
        return out

    def unpack(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """Split an (N, width) or (width,) array into named fields (views, no copy)."""
        data = np.asarray(data, dtype=np.float64)
        if data.shape[-1] != self.width:
            raise ValueError(f"transition vector has {data.shape[-1]} values, layout expects {self.width}")
        o, s = self.offsets, self.sizes
        return {name: data[..., o[name]:o[name] + s[name]] if name in VECTOR_FIELDS else data[..., o[name]]
                for name in FIELD_ORDER}
