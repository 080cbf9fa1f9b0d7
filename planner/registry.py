"""A named registry: the one shape behind the method, cost-term and model registries; and the
plugins (``--plugin``) that add to them from a user's own module."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Callable, Generic, Iterator, TypeVar

from planner.errors import CollocateError, ProblemError

T = TypeVar("T")


class Registry(Generic[T]):
    """Items by their ``name`` attribute, in registration order.

    Args:
        what: what an item is, for messages (``"method"``, ``"cost term"``).
        field: the input field that names an item, for the error of an unknown name.
        error: the error class of an unknown name.
    """

    def __init__(self, what: str, field: str, error: Callable[[str, str], CollocateError] = ProblemError) -> None:
        self.what = what
        self.field = field
        self.error = error
        self._items: dict[str, T] = {}

    def register(self, item: T) -> T:
        """Add an item; names are unique."""
        name = item.name
        if name in self._items:
            raise ValueError(f"a {self.what} named {name!r} is already registered")
        self._items[name] = item
        return item

    def get(self, name: str) -> T:
        """The item ``name``.

        Raises:
            CollocateError: of class ``error`` on ``field``, naming the known items.
        """
        try:
            return self._items[name]
        except KeyError:
            raise self.error(self.field, f"unknown {self.what} {name!r} (known: {', '.join(self._items)})") from None

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._items)

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[T]:
        return iter(self._items.values())


def is_plugin_file(spec: str) -> bool:
    """True when a ``--plugin`` value names a file (``my_models.py``, ``./lib/models.py``), not a module."""
    return spec.endswith(".py") or "/" in spec or "\\" in spec


def plugin_spec(spec: str) -> str:
    """A ``--plugin`` value as another process (a worker, started elsewhere) must import it: a file
    as its absolute path, a module name as given."""
    return str(Path(spec).expanduser().resolve()) if is_plugin_file(spec) else spec


def import_plugin(spec: str) -> ModuleType:
    """Import a plugin that registers models (or cost terms, methods) when it is imported.

    Args:
        spec: a module name found on ``sys.path`` or, failing that, as ``NAME.py`` in the current
            directory (no ``PYTHONPATH`` needed); or the path of a ``.py`` file.  A file is imported
            once per process, under its stem when that name is free.

    Raises:
        FileNotFoundError: no such file.
        ModuleNotFoundError: no such module, on ``sys.path`` or in the current directory.
        Exception: whatever the module raises while it is imported.
    """
    if not is_plugin_file(spec):
        try:
            return importlib.import_module(spec)
        except ModuleNotFoundError as exc:
            local = Path.cwd() / (spec.replace(".", "/") + ".py")
            if exc.name != spec.split(".")[0] or not local.is_file():
                raise
            return import_plugin(str(local))
    path = Path(spec).expanduser().resolve()
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    for module in list(sys.modules.values()):
        if getattr(module, "__file__", None) == str(path):
            return module
    name = path.stem if path.stem.isidentifier() and path.stem not in sys.modules else \
        f"collocate_plugin_{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"
    found = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(found)
    sys.modules[name] = module
    try:
        found.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


__all__ = ["Registry", "import_plugin", "plugin_spec", "is_plugin_file"]
