"""The fixed layout of one transition as a flat float64 vector.

The simulator publishes each step as one `std_msgs/Float64MultiArray`, a one-dimensional array as
`MultiArrayLayout` defines it: one `dim` of size = stride = the vector's width, `data_offset` 0, and a
label that names the fields in order with their lengths,

    seq,episode,step,obs:17,action:6,reward,next_obs:17,terminated,truncated

so a recorder or learner never has to pair messages. Within one task the layout, and so the message's
CDR byte size, is constant: readers can decode a whole block of messages with numpy.

Files recorded before this layout carry one `dim` per field with its offset in `stride` (which is not
what `stride` means); readers still accept that form (`from_dims`), writers no longer produce it.
See docs/interfaces.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cugro_ros.core.finite import FLOAT32_MAX, ObservationError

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

    @property
    def label(self) -> str:
        """The fields in order, a vector field with its length: 'seq,episode,step,obs:17,action:6,...'."""
        return ",".join(name if self.sizes[name] == 1 and name not in VECTOR_FIELDS else f"{name}:{self.sizes[name]}"
                        for name in FIELD_ORDER)

    def dims(self) -> list[tuple[str, int, int]]:
        """(label, size, stride) of `layout.dim`: one dimension of `width` values, the label naming the fields."""
        return [(self.label, self.width, self.width)]

    def legacy_dims(self) -> list[tuple[str, int, int]]:
        """The per-field (label, size, offset) dims of files recorded before `dims()` (read, never written)."""
        offsets = self.offsets
        return [(name, self.sizes[name], offsets[name]) for name in FIELD_ORDER]

    @classmethod
    def from_dims(cls, dims: list[tuple[str, int, int]]) -> TransitionLayout:
        """Rebuild the layout from received (label, size, stride) triples, in either form; raises ValueError."""
        dims = [tuple(d) for d in dims]
        if len(dims) == 1:
            label, size, stride = dims[0]
            sizes = {}
            for field in str(label).split(","):
                name, _, length = field.partition(":")
                try:
                    sizes[name] = int(length) if length else 1
                except ValueError:
                    raise ValueError(f"transition layout label {label!r}: {field!r} is not name or name:length") \
                        from None
            if list(sizes) != list(FIELD_ORDER):
                raise ValueError(f"transition layout label {label!r} does not name the fields {','.join(FIELD_ORDER)}")
            if sizes["obs"] < 1 or sizes["action"] < 1:
                raise ValueError(f"transition layout label {label!r}: obs and action need a length >= 1")
            layout = cls(obs_dim=sizes["obs"], act_dim=sizes["action"])
            if layout.dims() != dims:
                raise ValueError(f"transition layout {dims} does not match {layout.dims()} (size and stride "
                                 "are the width; scalar fields have length 1)")
            return layout
        sizes = {label: size for label, size, _ in dims}
        if [label for label, _, _ in dims] != list(FIELD_ORDER):
            raise ValueError(f"transition layout labels {[d[0] for d in dims]}: neither one dimension labelled "
                             f"'{cls(1, 1).label}'-like nor the fields {list(FIELD_ORDER)}")
        layout = cls(obs_dim=sizes["obs"], act_dim=sizes["action"])
        if layout.legacy_dims() != dims:
            raise ValueError(f"transition layout sizes/offsets {dims} do not match {layout.legacy_dims()}")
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

    def value_problems(self, data: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
        """Values no dataset or agent may take, in a (width,) vector or an (N, width) block:
        (field, reason, (N,) mask of the rows) for each field with a bad row.

        seq/episode/step: whole numbers in [0, 2^53) (`bad_counter`); terminated/truncated: 0 or 1
        (`bad_flag`); obs, action, reward, next_obs: finite (`not_finite`) and inside float32's range
        (`overflow`, core/finite.py: the networks compute in float32).
        """
        block = np.atleast_2d(np.asarray(data, dtype=np.float64))
        if self._all_valid(block):   # the common case (the recorder's hot path): a few whole-block ops
            return []
        f = self.unpack(block)
        found = []
        with np.errstate(invalid="ignore"):
            for name in ("seq", "episode", "step"):
                v = f[name]
                found.append((name, "bad_counter", ~((v >= 0) & (v < 2.0 ** 53) & (v == np.floor(v)))))
            for name in ("terminated", "truncated"):
                found.append((name, "bad_flag", (f[name] != 0.0) & (f[name] != 1.0)))
            for name in ("obs", "action", "reward", "next_obs"):
                v = f[name].reshape(len(f[name]), -1)
                finite = np.isfinite(v)
                found.append((name, "not_finite", ~finite.all(axis=1)))
                found.append((name, "overflow", (finite & (np.abs(v) > FLOAT32_MAX)).any(axis=1)))
        return [(name, reason, mask) for name, reason, mask in found if mask.any()]

    def _all_valid(self, block: np.ndarray) -> bool:
        o = self.offsets
        if not np.isfinite(block).all():
            return False
        counters = block[:, [o["seq"], o["episode"], o["step"]]]
        flags = block[:, [o["terminated"], o["truncated"]]]
        return bool(np.abs(block).max(initial=0.0) <= FLOAT32_MAX and (counters >= 0).all()
                    and (counters < 2.0 ** 53).all() and (counters == np.floor(counters)).all()
                    and ((flags == 0.0) | (flags == 1.0)).all())

    def check_values(self, data: np.ndarray) -> None:
        """`value_problems` as an error: raises ObservationError (a ValueError) with the first problem's reason."""
        problems = self.value_problems(data)
        if problems:
            name, reason, _ = problems[0]
            raise ObservationError(f"transition field '{name}': {VALUE_RULES[reason]}", reason)


VALUE_RULES = {"bad_counter": "must be a whole number in [0, 2^53)", "bad_flag": "must be 0 or 1",
               "not_finite": "contains NaN or inf", "overflow": "has a value beyond float32's range"}
