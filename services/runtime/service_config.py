"""The typed configuration of one service process, built once from its command line.

`service_base.service_main` parses the options and hands ``run`` a `ServiceConfig`: the options
every process shares (mode, timeouts, recording, state), plus ``options``, the service's own
frozen dataclass (`PlannerOptions`, `SimulatorOptions`, ...), built by the ``options`` function the
service passes to `service_main`. Below the command line nothing sees an ``argparse.Namespace``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

from common.errors import ConfigError
from services.runtime.checkpoint import StateConfig

O = TypeVar("O")  # noqa: E741 -- the service's own options


@dataclass(frozen=True)
class RecordingConfig:
    """Where a service's Rerun recording goes."""

    folder: Path = Path("recordings")  # <folder>/<mission_id>/<service>.rrd
    enabled: bool = True  # False: --no-rrd (a viewer URL still streams)
    viewer: str | None = None  # stream to this running viewer (gRPC URL) instead of a file


@dataclass(frozen=True)
class ServiceConfig(Generic[O]):
    """What every service process reads from its options; ``options`` is the service's own."""

    name: str  # the service: its liveliness token, its recording, its state files
    realtime: bool = False  # newest data at its own rate (hardware); False: lockstep
    startup_timeout_s: float = 120.0  # wait for the mission set-up (or the services), seconds
    step_timeout_s: float = 60.0  # wait for one step's inputs, seconds
    recording: RecordingConfig = RecordingConfig()  # the Rerun recording
    state: StateConfig | None = None  # with --state-dir: the step log and snapshots; None: no state
    options: O | None = None  # the service's own options (a frozen dataclass), None when it has none

    def __post_init__(self) -> None:
        for name in ("startup_timeout_s", "step_timeout_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0 < value < math.inf):
                raise ConfigError(f"{name} must be a finite number of seconds > 0, got {value!r}")

    @property
    def state_dir(self) -> Path | None:
        return self.state.state_dir if self.state is not None else None

    @classmethod
    def from_args(
        cls, name: str, args: argparse.Namespace, options: Callable[[argparse.Namespace], Any] | None = None
    ) -> ServiceConfig:
        """The config of the options of `service_base.add_service_options` (and `add_state_options`
        where the service has them); ``options(args)`` builds the service's own."""
        return cls(
            name=name,
            realtime=bool(args.realtime),
            startup_timeout_s=float(args.startup_timeout),
            step_timeout_s=float(args.step_timeout),
            recording=RecordingConfig(Path(args.recordings), enabled=not args.no_rrd, viewer=args.viewer),
            state=state_config_from_args(args),
            options=options(args) if options is not None else None,
        )


def state_config_from_args(args: argparse.Namespace) -> StateConfig | None:
    """The state options of `service_base.add_state_options` as a StateConfig; None without
    ``--state-dir`` (or for a service without those options)."""
    if getattr(args, "state_dir", None) is None:
        return None
    return StateConfig(Path(args.state_dir), snapshot_s=float(args.snapshot_s),
                       key_file=Path(args.state_key) if args.state_key else None)
