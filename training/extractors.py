"""Features extractors made for flocks: the neighbours are a set, not a fixed vector.

A copter's observation is its own fields (velocity, target, wall, obstacle, the commanded
r0 and v_flock, a scenario's own fields) and K neighbour slots, nearest first, each with
a relative position, a relative velocity, the age of the message and a mask
(:mod:`flockenv.task.fields`).  The extractors here read the slots as a set:

- each heard neighbour j is encoded by one small network ``phi`` from its slot (relative
  position and velocity, message age) and what is derived from it (distance, unit
  vector, distance / r0), with the commanded r0 and v_flock as context;
- ``deepsets``: the masked mean and the masked max of ``phi`` over the heard neighbours,
  and whether anyone is heard at all;
- ``attention``: multi-head attention with the copter's own state as the query over the
  heard neighbours and a learned null token, which is always there to attend to, so a
  copter that hears nobody gets a well-defined (learned) summary;
- the own fields are encoded by a network of their own; the features are the own
  encoding and the neighbours' summary side by side (SB3's policy and value heads
  follow).

Masked slots are never read (their content is replaced before any arithmetic), the
summary does not depend on the order of the slots, and no weight depends on K: K is
read from the observation's width on every call, ``(width - own width) / (2 D + 2)``,
so one network flies a flock of any size.  :class:`SetLayout` is what is recorded of the
observation layout (in ``run.json``) to find the fields again.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from flockenv.task.fields import NEIGHBOR_FIELDS
from flockenv.training.limits import LAYER_WIDTH, MAX_OBS_WIDTH, NEAREST

__all__ = ["SET_ARCHS", "SetLayout", "SetExtractor", "DeepSetsExtractor",
           "AttentionExtractor", "extractor_class", "check_config"]

#: The set architectures of ``flockenv train --arch`` (besides ``mlp``, SB3's MlpPolicy).
SET_ARCHS = ("deepsets", "attention")
_ACTIVATIONS = ("ReLU", "Tanh", "ELU", "SiLU", "GELU")
#: Dimensions of space a set layout may have.
DIMS = (1, 2, 3)
#: The forward pass groups copters by how many neighbours they hear: a copter that hears
#: c falls in the first group whose bound is >= c, and a group's slots are cut to the
#: most any of its copters hears, so that no group reads more than about half again the
#: slots it needs.  Neighbouring groups are then merged where reading the merged group's
#: empty slots costs less than one more call (:data:`GROUP_COST`).
GROUPS = (0, 1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768,
          1024, 1536, 2048, 3072, 4096)
#: What one more group costs, in slots read: the fixed cost of its calls (measured on one
#: CPU thread, about 1,000 slots' work for the attention encoder, forward and backward).
GROUP_COST = 1024


def _check_hidden(hidden, activation: str, where: str = "") -> None:
    LAYER_WIDTH.check("hidden", hidden, where)
    if activation not in _ACTIVATIONS:
        raise ValueError(f"{where}activation must be one of {list(_ACTIVATIONS)} "
                         f"(got {activation!r})")


def _check_nearest(nearest, where: str = "") -> None:
    if nearest is not None and not NEAREST.contains(nearest):
        raise ValueError(f"{where}nearest must be None (every heard neighbour) or {NEAREST} "
                         f"(got {nearest!r})")


def _check_heads(heads, hidden: int, where: str = "") -> None:
    if not LAYER_WIDTH.contains(heads) or hidden % heads:
        raise ValueError(f"{where}heads must be an integer >= 1 that divides hidden={hidden} "
                         f"(got {heads!r})")


@dataclass(frozen=True)
class SetLayout:
    """Where the fields are in a flat observation, without K.

    ``own``: the non-neighbour fields in layout order, ``(name, size)``; ``neighbors_at``:
    how many of them come before the neighbour block (a scenario's own fields follow it);
    ``dim``: D.  The neighbour block is :data:`~flockenv.task.fields.NEIGHBOR_FIELDS`,
    field-major: K·D relative positions, K·D relative velocities, K ages, K masks.
    """

    own: tuple
    neighbors_at: int
    dim: int

    @classmethod
    def of(cls, layout: dict, dim: int) -> "SetLayout":
        """The set layout of an observation layout (``{field: slice}``, :func:`flockenv.
        observation.obs_layout`)."""
        names = list(layout)
        missing = [n for n in NEIGHBOR_FIELDS if n not in layout]
        if missing:
            raise ValueError(f"a set architecture needs the neighbour fields; the observation "
                             f"lacks {missing}")
        first = names.index(NEIGHBOR_FIELDS[0])
        if names[first:first + len(NEIGHBOR_FIELDS)] != list(NEIGHBOR_FIELDS):
            raise ValueError(f"the neighbour fields must follow each other in the layout, in "
                             f"the order {list(NEIGHBOR_FIELDS)} (got {names})")
        own = tuple((n, layout[n].stop - layout[n].start) for n in names
                    if n not in NEIGHBOR_FIELDS)
        return cls(own=own, neighbors_at=first, dim=int(dim))

    @classmethod
    def from_json(cls, d, source="run.json") -> "SetLayout":
        try:
            own = tuple((str(n), int(s)) for n, s in d["own"])
            lay = cls(own=own, neighbors_at=int(d["neighbors_at"]), dim=int(d["dim"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{source}: invalid set layout ({type(e).__name__}: {e}): it needs "
                             f"own [[name, size], ...], neighbors_at and dim") from None
        if not 0 <= lay.neighbors_at <= len(own) or lay.dim not in DIMS \
                or any(s < 1 for _, s in own) or lay.own_width > MAX_OBS_WIDTH:
            raise ValueError(f"{source}: invalid set layout {d!r}: it needs dim in {list(DIMS)}, "
                             f"fields of size >= 1 and at most {MAX_OBS_WIDTH} in all")
        return lay

    def to_json(self) -> dict:
        return {"own": [list(f) for f in self.own], "neighbors_at": self.neighbors_at,
                "dim": self.dim}

    @property
    def own_width(self) -> int:
        return sum(s for _, s in self.own)

    @property
    def before(self) -> int:
        """Width of the own fields before the neighbour block."""
        return sum(s for _, s in self.own[:self.neighbors_at])

    @property
    def slot_width(self) -> int:
        return 2 * self.dim + 2

    def k_of(self, width: int) -> int:
        """K of an observation ``width`` wide (ValueError if no K fits)."""
        k, rest = divmod(width - self.own_width, self.slot_width)
        if width < self.own_width or rest:
            raise ValueError(f"an observation {width} wide does not fit this network: its own "
                             f"fields take {self.own_width} and each neighbour slot "
                             f"{self.slot_width}")
        return k

    def layout(self, k: int) -> dict:
        """The ``{field: slice}`` layout of this set layout with ``k`` neighbour slots."""
        sizes = dict(zip(NEIGHBOR_FIELDS, (k * self.dim, k * self.dim, k, k)))
        order = [*self.own[:self.neighbors_at], *sizes.items(), *self.own[self.neighbors_at:]]
        out, start = {}, 0
        for name, size in order:
            out[name] = slice(start, start + size)
            start += size
        return out

    def own_index(self, name: str) -> int | None:
        """Offset of own field ``name`` in the concatenated own fields (None: absent)."""
        start = 0
        for n, s in self.own:
            if n == name:
                return start
            start += s
        return None


def _groups(counts, order) -> list:
    """``[(rows, k), ...]``: the copters ``order`` (sorted by the neighbours they read,
    ``counts``) in groups of contiguous counts, each read up to its largest count ``k``:
    the groups of :data:`GROUPS`, merged where that costs fewer slots than
    :data:`GROUP_COST` per group (the partition of least cost, in one pass)."""
    bounds = torch.as_tensor(GROUPS, dtype=counts.dtype, device=counts.device)
    sizes = torch.unique_consecutive(torch.bucketize(counts, bounds), return_counts=True)[1]
    ends = torch.cumsum(sizes, 0)
    ks, ends = counts[ends - 1].tolist(), ends.tolist()
    g = len(ends)
    best, cut = [0.0] + [float("inf")] * g, [0] * (g + 1)
    for j in range(1, g + 1):       # best[j]: the cheapest partition of the first j groups
        start_j = ends[j - 1]
        for i in range(j - 1, -1, -1):
            rows = start_j - (ends[i - 1] if i else 0)
            c = best[i] + rows * ks[j - 1] + GROUP_COST
            if c < best[j]:
                best[j], cut[j] = c, i
    out, j = [], g
    while j > 0:
        i = cut[j]
        start = ends[i - 1] if i else 0
        out.append((order[start:ends[j - 1]], ks[j - 1]))
        j = i
    return out[::-1]


def _mlp(sizes, act, inplace: bool = False) -> nn.Sequential:
    """Linear layers, each followed by ``act`` (in place where ``inplace`` and ``act`` can:
    the same values, without a copy of each layer's output)."""
    kw = {"inplace": True} if inplace and "inplace" in inspect.signature(act).parameters else {}
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), act(**kw)]
    return nn.Sequential(*layers)


class SetExtractor(BaseFeaturesExtractor):
    """What both set extractors share: reading the fields, encoding the own fields and
    each heard neighbour.  ``layout``: the :class:`SetLayout` (or its JSON form);
    ``hidden``: the width of every encoding; ``activation``: a ``torch.nn`` name;
    ``nearest``: read at most that many heard neighbours, the nearest (the slots come
    nearest first), or every one (``None``)."""

    kind = ""

    def __init__(self, observation_space, layout, hidden: int = 64, activation: str = "ReLU",
                 nearest: int | None = None, summary_dim: int = 0):
        lay = layout if isinstance(layout, SetLayout) else SetLayout.from_json(layout)
        _check_hidden(hidden, activation)
        _check_nearest(nearest)
        lay.k_of(int(np.prod(observation_space.shape)))   # the space must fit the layout
        super().__init__(observation_space, features_dim=hidden + summary_dim)
        self.layout, self.hidden, self.activation = lay, hidden, activation
        self.nearest = nearest
        act = getattr(nn, activation)
        D = lay.dim
        self._r0 = lay.own_index("r0")
        self._v_flock = lay.own_index("v_flock")
        context = sum(i is not None for i in (self._r0, self._v_flock))
        # per neighbour: rel pos, unit vector, rel vel (3 D), age, distance, distance / r0
        self.slot_inputs = 3 * D + 2 + (self._r0 is not None) + context
        self.own_net = _mlp([lay.own_width, hidden, hidden], act)
        self.phi = _mlp([self.slot_inputs, hidden, hidden], act, inplace=True)

    def read(self, obs: torch.Tensor):
        """The fields of ``obs`` (B, width): own (B, own width) and the slots' relative
        position and velocity (B, K, D), age (B, K, 1) and mask (B, K) bool, the heard
        slots first (the observation has them first, nearest first; any other order is
        put so, keeping the heard ones' order)."""
        lay, D = self.layout, self.layout.dim
        B, W = obs.shape
        K = lay.k_of(W)
        b0 = lay.before
        own = torch.cat([obs[:, :b0], obs[:, b0 + K * lay.slot_width:]], dim=1)
        rel = obs[:, b0:b0 + K * D].reshape(B, K, D)
        vel = obs[:, b0 + K * D:b0 + 2 * K * D].reshape(B, K, D)
        age = obs[:, b0 + 2 * K * D:b0 + 2 * K * D + K].reshape(B, K, 1)
        mask = obs[:, b0 + 2 * K * D + K:b0 + 2 * K * D + 2 * K] > 0.5
        if K > 1 and bool((mask[:, 1:] & ~mask[:, :-1]).any()):
            order = torch.sort((~mask).to(torch.int8), dim=1, stable=True).indices
            rel = rel.gather(1, order[..., None].expand(B, K, D))
            vel = vel.gather(1, order[..., None].expand(B, K, D))
            age = age.gather(1, order[..., None])
            mask = mask.gather(1, order)
        if self.nearest is not None and K > self.nearest:
            rel, vel, age, mask = (x[:, :self.nearest] for x in (rel, vel, age, mask))
        return own, rel, vel, age, mask

    def slot_features(self, own, rel, vel, age, mask) -> torch.Tensor:
        """(n, k, slot inputs): what ``phi`` reads of each slot (masked slots read as 0)."""
        n, k, _ = rel.shape
        keep = mask[..., None]
        # a masked slot is never read: its content is replaced before any arithmetic
        rel, vel, age = (torch.where(keep, x, torch.zeros_like(x)) for x in (rel, vel, age))
        dist = torch.sqrt((rel * rel).sum(-1, keepdim=True) + 1e-12)
        parts = [rel, rel / torch.clamp(dist, min=1e-6), vel, age, dist]
        ctx = []
        if self._r0 is not None:
            r0 = own[:, self._r0:self._r0 + 1]
            parts.append(dist / torch.clamp(r0, min=1e-3)[:, None, :])
            ctx.append(r0)
        if self._v_flock is not None:
            ctx.append(own[:, self._v_flock:self._v_flock + 1])
        if ctx:
            parts.append(torch.cat(ctx, 1)[:, None, :].expand(n, k, len(ctx)))
        return torch.cat(parts, -1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The features of ``obs`` (B, width).  The copters are grouped by how many they
        hear (:data:`GROUPS`), and each group's slots are cut to its largest count: the
        work follows the neighbours heard, not the slots (a mixture pads small flocks to
        the largest one's K), in one dense call per group."""
        own, rel, vel, age, mask = self.read(obs)
        own_h = self.own_net(own)
        context = self.prepare(own_h)
        count = mask.sum(1)
        pooled = []
        order = torch.argsort(count, stable=True)
        for idx, k in _groups(count[order], order):
            m = mask[idx, :k]
            x = self.slot_features(own[idx], rel[idx, :k], vel[idx, :k], age[idx, :k], m)
            phi = self.phi(x.reshape(-1, x.shape[-1])).reshape(len(idx), k, self.hidden)
            pooled.append(self.pool([c[idx] for c in context], phi, m))
        back = torch.empty_like(order)
        back[order] = torch.arange(len(order), device=order.device)
        return torch.cat([own_h, self.finish(torch.cat(pooled)[back])], dim=1)

    def prepare(self, own_h) -> list:
        """What :meth:`pool` reads of each copter besides its slots (row-indexed tensors)."""
        return []

    def pool(self, context, phi, mask) -> torch.Tensor:  # pragma: no cover - abstract
        """The summary of a group's heard neighbours: ``phi`` (n, k, hidden), ``mask``
        (n, k)."""
        raise NotImplementedError

    def finish(self, pooled) -> torch.Tensor:
        """The neighbours' features from the pooled summaries (B, ...)."""
        return pooled

    def config(self) -> dict:
        """The keyword arguments that rebuild this extractor (``run.json``)."""
        return {"layout": self.layout.to_json(), "hidden": self.hidden,
                "activation": self.activation,
                **({"nearest": self.nearest} if self.nearest is not None else {})}


class DeepSetsExtractor(SetExtractor):
    """DeepSets: the masked mean and masked max of ``phi`` over the heard neighbours, and
    1 when anyone is heard (both are 0 when nobody is)."""

    kind = "deepsets"

    def __init__(self, observation_space, layout, hidden: int = 64, activation: str = "ReLU",
                 nearest: int | None = None):
        super().__init__(observation_space, layout, hidden, activation, nearest,
                         summary_dim=2 * hidden + 1)

    def pool(self, context, phi, mask):
        n, k, h = phi.shape
        if k == 0:
            return phi.new_zeros(n, 2 * h + 1)
        keep = mask[..., None]
        count = keep.sum(1).to(phi.dtype)                              # (n, 1)
        mean = torch.where(keep, phi, torch.zeros_like(phi)).sum(1) / torch.clamp(count, min=1.0)
        big = torch.where(keep, phi, torch.full_like(phi, -torch.inf)).amax(1)
        heard = count > 0
        top = torch.where(heard, big, torch.zeros_like(big))
        return torch.cat([mean, top, heard.to(phi.dtype)], dim=1)


class AttentionExtractor(SetExtractor):
    """Multi-head attention, the own encoding as the query, over the heard neighbours and
    a learned null token (always attended to, so that hearing nobody is handled).

    Keys and values are linear in ``phi``, so neither is formed per neighbour: a head's
    score of token j is ``phi_j . (W_k^T q) + q . b_k``, and its output is ``W_v`` times
    the attention-weighted mean of the tokens plus ``b_v`` (the weights sum to 1).  That
    is the same function as projecting every token, in a third of the work."""

    kind = "attention"

    def __init__(self, observation_space, layout, hidden: int = 64, activation: str = "ReLU",
                 nearest: int | None = None, heads: int = 4):
        _check_heads(heads, hidden)
        super().__init__(observation_space, layout, hidden, activation, nearest,
                         summary_dim=hidden)
        self.heads = heads
        self.query = nn.Linear(hidden, hidden)
        self.key = nn.Linear(hidden, hidden)
        self.value = nn.Linear(hidden, hidden)
        self.null = nn.Parameter(torch.zeros(hidden))
        self.out = nn.Sequential(nn.Linear(hidden, hidden), getattr(nn, activation)())

    def prepare(self, own_h):
        B, h = own_h.shape
        H = self.heads
        dh = h // H
        q = self.query(own_h).reshape(B, H, dh) / dh ** 0.5
        qk = torch.einsum("bhd,hde->bhe", q, self.key.weight.reshape(H, dh, h))   # (B, H, h)
        qb = (q * self.key.bias.reshape(H, dh)).sum(-1)                            # (B, H)
        return [qk, qb, qk @ self.null + qb]          # the null token's scores last

    def pool(self, context, phi, mask):
        """(n, H, hidden): each head's attention-weighted mean of the tokens."""
        qk, qb, null_score = context
        scores = torch.einsum("nke,nhe->nkh", phi, qk) + qb[:, None, :]             # (n, k, H)
        scores = scores.masked_fill(~mask[..., None], -torch.inf)
        att = torch.softmax(torch.cat([null_score[:, None, :], scores], dim=1), dim=1)
        return att[:, 0, :, None] * self.null + torch.einsum("nkh,nke->nhe", att[:, 1:], phi)

    def finish(self, pooled):
        B, H, h = pooled.shape
        dh = h // H
        values = torch.einsum("bhe,hde->bhd", pooled, self.value.weight.reshape(H, dh, h))
        return self.out((values + self.value.bias.reshape(H, dh)).reshape(B, h))

    def config(self) -> dict:
        return {**super().config(), "heads": self.heads}


_CLASSES = {"deepsets": DeepSetsExtractor, "attention": AttentionExtractor}


def extractor_class(arch: str):
    """The extractor class of a set architecture name."""
    if arch not in _CLASSES:
        raise ValueError(f"arch must be one of {list(_CLASSES)} for a features extractor "
                         f"(got {arch!r})")
    return _CLASSES[arch]


def check_config(record, source="run.json") -> tuple:
    """(class, keyword arguments) of a ``features_extractor`` record of ``run.json``
    (``{"kind": ..., "layout": ..., "hidden": ..., ...}``), every value checked against its
    range before anything is built: a ValueError names ``source`` and the value."""
    where = f"{source}: invalid policy architecture: features_extractor "
    if not isinstance(record, dict):
        raise ValueError(f"{where}must be an object")
    kwargs = dict(record)
    try:
        cls = extractor_class(kwargs.pop("kind", None))
    except ValueError as e:
        raise ValueError(f"{where}{e}") from None
    allowed = {"layout", "hidden", "activation", "nearest"}
    if cls is AttentionExtractor:
        allowed.add("heads")
    unknown = sorted(set(kwargs) - allowed)
    if unknown or "layout" not in kwargs:
        raise ValueError(f"{where}takes {sorted(allowed)} and needs layout (got {sorted(kwargs)})")
    SetLayout.from_json(kwargs["layout"], source)
    given = {**{name: p.default for name, p in inspect.signature(cls).parameters.items()
                if name in allowed and p.default is not p.empty}, **kwargs}
    _check_hidden(given["hidden"], given["activation"], where)
    _check_nearest(given["nearest"], where)
    if cls is AttentionExtractor:
        _check_heads(given["heads"], given["hidden"], where)
    return cls, kwargs
