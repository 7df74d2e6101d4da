"""One registry per swappable part (STYLE.md 4): names -> factories, filled at the implementation.

An implementation registers itself with a decorator (``@STRATEGIES.register("greedy")`` above its
class); a name registered twice is refused (ConfigError), so one implementation cannot silently
replace another. The package of the part imports its implementation modules, so the registry is
complete as soon as the package is imported: no import strings, no late imports that loop back.

A registry is filled while its package is imported and only read afterwards; `unregister` exists
for tests that register a probe.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Generic, TypeVar

from common.errors import ConfigError

Factory = TypeVar("Factory", bound=Callable)


class Registry(Mapping[str, Factory], Generic[Factory]):
    """The factories of one kind of part (``kind``: "strategy", "follower", ...), by name."""

    def __init__(self, kind: str) -> None:
        self._kind = kind
        self._factories: dict[str, Factory] = {}

    def register(self, name: str) -> Callable[[Factory], Factory]:
        """Decorator: register the decorated factory (a class or a function) under ``name``."""
        if not isinstance(name, str) or not name:
            raise ConfigError(f"a {self._kind} name must be a non-empty string, got {name!r}")

        def add(factory: Factory) -> Factory:
            if name in self._factories:
                raise ConfigError(f"{self._kind} {name!r} is registered twice "
                                  f"({self._factories[name].__qualname__} and {factory.__qualname__})")
            self._factories[name] = factory
            return factory

        return add

    def unregister(self, name: str) -> None:
        self._factories.pop(name, None)

    def get_factory(self, name: str) -> Factory:
        """The factory of ``name``; an unknown name is a ConfigError listing the known ones."""
        try:
            return self._factories[name]
        except (KeyError, TypeError):
            choices = ", ".join(sorted(self))
            raise ConfigError(f"unknown {self._kind} {name!r}; choose one of: {choices}") from None

    def __getitem__(self, name: str) -> Factory:
        return self._factories[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._factories)

    def __len__(self) -> int:
        return len(self._factories)


__all__ = ["Registry"]
