"""One name -> object registry, the shape of every extension point (docs/extending.md).

:class:`Registry` is a ``dict`` (iteration in registration order, ``in``, ``[name]``) with the three checked
operations every registry of the package needs: :meth:`~Registry.register` (a duplicate name is an error unless
``overwrite``), :meth:`~Registry.unregister` and :meth:`~Registry.get_checked` (an unknown name is an error that
names the valid ones). Used by the shapes (``models.shapes``), the policy states (``rl.states``), the evaluation
metrics (``rl.metrics``) and the engines (``engine``).
"""

from __future__ import annotations

from typing import Any


class Registry(dict):
    """Registered objects by name; ``kind`` names them in errors (``"state"``, ``"engine"``, ...)."""

    def __init__(self, kind: str, plural: str | None = None, item_type: type | None = None):
        super().__init__()
        self.kind, self.plural, self.item_type = kind, plural or f"{kind}s", item_type

    def register(self, name: str, obj: Any, overwrite: bool = False) -> Any:
        """Add ``obj`` as ``name``; returns it. ``TypeError`` for an object of another type than ``item_type``,
        ``ValueError`` for a taken name unless ``overwrite``."""
        if self.item_type is not None and not isinstance(obj, self.item_type):
            raise TypeError(f"register_{self.kind.replace(' ', '_')} needs a {self.item_type.__name__}, "
                            f"got {type(obj).__name__}")
        if name in self and not overwrite:
            raise ValueError(f"{self.kind} {name!r} is already registered (pass overwrite=True to replace it)")
        self[name] = obj
        return obj

    def unregister(self, name: str) -> None:
        """Remove ``name`` (tests that register one clean up with this)."""
        if name not in self:
            raise ValueError(f"{self.kind} {name!r} is not registered; registered {self.plural} are {list(self)}")
        del self[name]

    def get_checked(self, name: str) -> Any:
        """The object of ``name``, or ``ValueError`` naming the valid ones (``"state='x'; valid states are [...]"``)."""
        if not isinstance(name, str) or name not in self:
            raise ValueError(f"{self.kind.split()[-1]}={name!r}; valid {self.plural} are {list(self)}")
        return self[name]
