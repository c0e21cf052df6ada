"""The learners' replay memory: one preallocated ring buffer of named fields.

PTD replays transitions from it (obs, action, reward, next obs, terminal and exploratory
flags); distillation aggregates the visited states with their experts' labels in it
(DAgger's data aggregation). Each field is a tensor of ``capacity`` rows; ``add`` writes
after the newest row, overwriting the oldest once full.
"""

from __future__ import annotations

from typing import Any

import torch


class RingBuffer:
    """Preallocated ring buffer: field ``name`` is the tensor ``self.<name>`` of shape
    ``(capacity, *shapes[name])`` (float32 unless ``dtypes`` says otherwise); keeps the
    newest ``capacity`` rows."""

    def __init__(
        self, capacity: int, shapes: dict[str, tuple[int, ...]],
        dtypes: dict[str, torch.dtype] | None = None,
    ):
        self.capacity = int(capacity)
        self.fields = tuple(shapes)
        self._row = {k: (tuple(shape), (dtypes or {}).get(k, torch.float32))
                     for k, shape in shapes.items()}  # each field's row shape and dtype
        self.ptr = 0  # next row to write
        self.size = 0
        for k in self.fields:
            if hasattr(self, k):
                raise ValueError(f"a ring buffer field cannot be named {k!r}")
            setattr(self, k, self._zeros(self.capacity, k))

    def __len__(self) -> int:
        return self.size

    def add(self, **batch: torch.Tensor) -> None:
        """Append n rows (each field a tensor with n rows), overwriting the oldest; of more
        than ``capacity`` rows at once only the newest ``capacity`` are kept."""
        n = batch[self.fields[0]].shape[0]
        if n > self.capacity:
            batch = {k: v[n - self.capacity :] for k, v in batch.items()}
            n = self.capacity
        first = min(n, self.capacity - self.ptr)
        for k in self.fields:
            dst, src = getattr(self, k), batch[k]
            dst[self.ptr : self.ptr + first] = src[:first]
            if first < n:
                dst[: n - first] = src[first:]
        self.ptr = (self.ptr + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample_index(self, n: int, generator: torch.Generator) -> torch.Tensor:
        """n row indices, uniform with replacement over the stored rows."""
        return torch.randint(0, self.size, (n,), generator=generator)

    def empty_batch(self, n: int) -> dict[str, torch.Tensor]:
        """Zeroed tensors for n rows of every field: a minibatch to ``gather`` into."""
        return {k: self._zeros(n, k) for k in self.fields}

    def _zeros(self, n: int, field: str) -> torch.Tensor:
        shape, dtype = self._row[field]
        return torch.zeros((n, *shape), dtype=dtype)

    def gather(
        self, index: torch.Tensor, out: dict[str, torch.Tensor] | None = None
    ) -> dict[str, torch.Tensor]:
        """Every field's rows ``index``, written into ``out``'s tensors where given (a
        preallocated minibatch of ``len(index)`` rows)."""
        return {
            k: torch.index_select(getattr(self, k), 0, index, out=None if out is None else out[k])
            for k in self.fields
        }

    def ordered(self, name: str) -> torch.Tensor:
        """A field's stored rows, oldest first."""
        t = getattr(self, name)
        if self.size < self.capacity:
            return t[: self.size]
        return torch.cat([t[self.ptr :], t[: self.ptr]])

    def state_dict(self) -> dict[str, Any]:
        """The stored rows of each field (by name), ``ptr``, ``size`` and ``capacity``."""
        out: dict[str, Any] = {k: getattr(self, k)[: self.size].clone() for k in self.fields}
        out.update(ptr=self.ptr, size=self.size, capacity=self.capacity)
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s rows and position (``capacity``, where the state
        has it, must be this buffer's)."""
        if "capacity" in state and int(state["capacity"]) != self.capacity:
            raise ValueError(
                f"replay capacity {state['capacity']} in the checkpoint, {self.capacity} here"
            )
        size = int(state["size"])
        for k in self.fields:
            getattr(self, k)[:size] = state[k]
        self.ptr, self.size = int(state["ptr"]), size
