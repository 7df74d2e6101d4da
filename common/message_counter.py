"""Counts of accepted and rejected payloads per key (what the services report about their inputs)."""

import threading
from dataclasses import dataclass


@dataclass(frozen=True)
class CounterEntry:
    """Accepted / rejected payloads on one key."""

    accepted: int  # payloads decoded successfully
    rejected: int  # payloads refused by decode
    last_error: str | None  # text of the last refusal


class MessageCounter:
    """Thread-safe counts of accepted and rejected payloads per key, with the last error text."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, list] = {}

    def _entry(self, key: str) -> list:
        return self._counts.setdefault(key, [0, 0, None])

    def accept(self, key: str) -> None:
        with self._lock:
            self._entry(key)[0] += 1

    def reject(self, key: str, error: str) -> int:
        """Count a refusal; return the number of refusals on this key so far."""
        with self._lock:
            e = self._entry(key)
            e[1] += 1
            e[2] = error
            return e[1]

    def get(self, key: str) -> CounterEntry:
        with self._lock:
            a, r, err = self._counts.get(key, (0, 0, None))
            return CounterEntry(a, r, err)

    def accepted(self, key: str) -> int:
        return self.get(key).accepted

    def rejected(self, key: str) -> int:
        return self.get(key).rejected

    def last_error(self, key: str) -> str | None:
        return self.get(key).last_error

    def snapshot(self) -> dict[str, CounterEntry]:
        with self._lock:
            return {k: CounterEntry(*v) for k, v in self._counts.items()}
