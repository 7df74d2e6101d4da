"""What every service process shares: its options, the mission set-up over the network, Rerun.

Options can also come from environment variables (for docker compose): ``MADA_ROBOT``,
``MADA_ZENOH_MODE``, ``MADA_LISTEN``, ``MADA_CONNECT`` (comma-separated endpoints),
``MADA_ZENOH_CONFIG``, ``MADA_RECORDINGS``, ``MADA_VIEWER``, ``MADA_STATE_DIR``; ``MADA_HEARTBEAT`` (a
file rewritten every 2 s while the service is announced and connected, for the healthcheck).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from common import messages as m
from common.errors import UserInputError
from common.grid import GridMap
from common.keys import Keys
from common.mission.config import MissionConfig
from common.mission.setup import MissionSetup, setup_from_grid
from services.runtime import Node, ZenohConfig, install_signal_handlers
from services.runtime.checkpoint import StateConfig
from services.runtime.service_config import ServiceConfig

EXIT_USAGE = 2


class ServiceParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def _env_list(name: str) -> list[str]:
    value = os.environ.get(name, "")
    return [v.strip() for v in value.split(",") if v.strip()]


def add_service_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--robot", default=os.environ.get("MADA_ROBOT", "robot"), help="robot namespace of the keys"
    )
    p.add_argument(
        "--zenoh-mode",
        default=os.environ.get("MADA_ZENOH_MODE", "peer"),
        choices=("peer", "client", "router"),
    )
    p.add_argument(
        "--listen", action="append", default=_env_list("MADA_LISTEN"), help="zenoh endpoint to listen on"
    )
    p.add_argument(
        "--connect", action="append", default=_env_list("MADA_CONNECT"), help="zenoh endpoint to connect to"
    )
    p.add_argument(
        "--zenoh-config", default=os.environ.get("MADA_ZENOH_CONFIG"), help="zenoh JSON5 config file"
    )
    p.add_argument(
        "--recordings",
        type=Path,
        default=Path(os.environ.get("MADA_RECORDINGS", "recordings")),
        help="folder of the Rerun recordings (<folder>/<mission_id>/<service>.rrd)",
    )
    p.add_argument("--no-rrd", action="store_true", help="do not write a recording")
    p.add_argument(
        "--viewer",
        default=os.environ.get("MADA_VIEWER") or None,  # empty (compose's default): files
        help="stream to a running Rerun viewer at this gRPC URL instead of a file "
        "(rerun+http://HOST:9876/proxy; env MADA_VIEWER)",
    )
    p.add_argument(
        "--startup-timeout", type=positive_seconds, default=120.0,
        help="seconds to wait for the mission set-up",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        default=os.environ.get("MADA_REALTIME", "") == "1",
        help="real-time mode: work on the newest data at its own rate (hardware); default lockstep",
    )
    p.add_argument(
        "--step-timeout", type=positive_seconds, default=60.0, help="seconds to wait for one step's inputs"
    )


def add_state_options(p: argparse.ArgumentParser) -> None:
    """``--state-dir`` and ``--snapshot-s``: the services that can resume after a crash."""
    p.add_argument(
        "--state-dir",
        type=Path,
        default=Path(os.environ["MADA_STATE_DIR"]) if os.environ.get("MADA_STATE_DIR") else None,
        help="keep this service's state in DIR/<mission_id>/ (step log + snapshots): a restart resumes "
        "where it stopped (see services/runtime/checkpoint.py)",
    )
    p.add_argument(
        "--state-key",
        type=Path,
        default=None,
        help="file of the key that signs the snapshots, outside the state folder (env MADA_STATE_KEY_FILE; "
        "default ~/.config/mada/state.key, created on first use)",
    )
    p.add_argument(
        "--snapshot-s",
        type=_non_negative_float,
        default=StateConfig.snapshot_s,
        help="with --state-dir: snapshot the state once the steps since the last snapshot took this "
        "many seconds of computation (bounds the replay on restart)",
    )


def positive_seconds(text: str) -> float:
    """A duration option: a finite number > 0 (a NaN timeout never fires, a zero one spins)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text}")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (value >= 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text}")
    return value


def zenoh_config_from_args(args: argparse.Namespace) -> ZenohConfig:
    return ZenohConfig(
        mode=args.zenoh_mode,
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        config_file=args.zenoh_config,
    )


# -- the map on the wire --------------------------------------------------------------------
def map_msg(grid: GridMap) -> m.MapMsg:
    return m.MapMsg.from_masks(
        grid.name, grid.resolution_m, grid.origin_xy_m, grid.origin_yaw_rad, grid.free, grid.occupied
    )


def grid_of(msg: m.MapMsg) -> GridMap:
    return GridMap(
        name=msg.name,
        free=msg.free_mask(),
        occupied=msg.occupied_mask(),
        resolution_m=msg.resolution_m,
        origin_xy_m=(msg.origin_x_m, msg.origin_y_m),
        origin_yaw_rad=msg.origin_yaw_rad,
    )


@dataclass(frozen=True, eq=False)
class NetworkSetup:
    mission_id: str
    setup: MissionSetup


def fetch_setup(node: Node, timeout_s: float) -> NetworkSetup:
    """Ask the simulator (or bridge) for the mission config and the map; build the same set-up."""
    keys = node.keys
    cfg_msg = node.get(keys.mission_config, m.MissionConfigMsg, timeout_s=timeout_s)
    if cfg_msg is None:
        raise UserInputError(f"no mission configuration on {keys.mission_config} within {timeout_s:.0f} s")
    map_in = node.get(keys.map, m.MapMsg, timeout_s=timeout_s)
    if map_in is None:
        raise UserInputError(f"no map on {keys.map} within {timeout_s:.0f} s")
    cfg = MissionConfig.from_json(cfg_msg.config_json)
    return NetworkSetup(cfg_msg.mission_id, setup_from_grid(cfg, grid_of(map_in)))


def fetch_snapshot(node: Node, shape: tuple[int, int], timeout_s: float = 2.0) -> m.ObservedSnapshot | None:
    """The cells seen (and discarded) so far, from whichever other service holds them (or None)."""
    snap = node.get(node.keys.observed_snapshot, m.ObservedSnapshot, timeout_s=timeout_s)
    if snap is None or tuple(snap.shape) != tuple(shape):
        return None
    return snap


def apply_snapshot(observed, snap: m.ObservedSnapshot) -> int:
    """Merge a snapshot into an ObservedMap; the number of cells it added."""
    import numpy as np

    n = observed.mark_observed(np.flatnonzero(snap.observed_mask()))
    observed.discard(snap.discarded_mask())
    return n


def restore_observed(node: Node, observed, timeout_s: float = 2.0) -> int:
    """A late-joining or restarted service asks for the cells seen (and discarded) so far.

    Any service holding the mission state answers `observed_snapshot`; at the start of a mission
    the snapshot is empty. Returns the number of cells restored.
    """
    snap = fetch_snapshot(node, observed.target.shape, timeout_s=timeout_s)
    if snap is None:
        return 0
    n = apply_snapshot(observed, snap)
    if n:
        node.log(f"restored {n} observed cells from the snapshot of step {snap.step}")
    return n


def serve_observed(node: Node, observed, lock, last: dict) -> None:
    """Answer `observed_snapshot` with this service's observed / discarded cells.

    Before the first step the answer is the (empty) state of step 0. The perception and the
    planner ask on their first step, not at start-up: by then every service of the lockstep
    stack has declared this queryable (the simulator starts only once all are alive, and they
    announce after declaring it), so the answer comes at once instead of after a timeout.
    """

    def snapshot() -> m.ObservedSnapshot:
        with lock:
            return m.ObservedSnapshot.from_masks(
                last["stamp_s"], max(last["step"], 0), observed.observed, observed.discarded
            )

    node.queryable(node.keys.observed_snapshot, snapshot)


def last_step(setup: MissionSetup) -> int:
    """The mission's last step: lockstep joiners refuse any step above it (common.message_rules)."""
    from common.message_rules import max_step

    return max_step(setup.cfg.max_time_s, setup.cfg.dt_s)


def stamp_guard(*, realtime: bool):
    """Stamps monotonic per source; in real time also not ahead of the wall clock (FUTURE_S)."""
    from common.message_rules import FUTURE_S, StampGuard

    return StampGuard(future_s=FUTURE_S if realtime else None)


def refuse_step(node: Node, inputs, key: str, k: int, why: str) -> None:
    """Count and log a step whose inputs break a rule; a lockstep joiner takes the step again when
    the simulator resends it (the refused message changed nothing)."""
    node.reject(key, f"step {k}: {why}")
    inputs.retract(k)


def open_service_recording(
    config: ServiceConfig, mission_id: str, *, resumed_at: int | None = None, mission=None
):
    """The service's Rerun recording (file or viewer), or None with --no-rrd; ``mission`` (the
    MissionConfig) becomes its properties and name.

    A service resumed after step k writes ``<service>.resumed-<k>.rrd`` beside the recording of
    the process that died, which stays as it was (readable, up to what it had flushed).
    """
    rec = config.recording
    if not rec.enabled and not rec.viewer:
        return None
    from services.viz.rerun_log import open_recording

    service = config.name
    out_dir = None if rec.viewer else rec.folder / mission_id
    name = service if resumed_at is None else f"{service}.resumed-{resumed_at}"
    n = 1
    while resumed_at is not None and out_dir is not None and (out_dir / f"{name}.rrd").exists():
        n += 1  # resumed twice after the same step: never overwrite a recording
        name = f"{service}.resumed-{resumed_at}-{n}"
    return open_recording(mission_id, service=name, out_dir=out_dir, connect=rec.viewer, mission=mission)


HEARTBEAT_ENV = "MADA_HEARTBEAT"  # file a service rewrites every HEARTBEAT_PERIOD_S while healthy
HEARTBEAT_PERIOD_S = 2.0


def _start_heartbeat(node: Node, path: str) -> threading.Event | None:
    """With ``MADA_HEARTBEAT=FILE``: a thread writes "<service> <unix time>" to FILE every 2 s while
    the node is announced and connected (``Node.healthy``): the container healthcheck reads the
    file (``python -m services.runtime.health --heartbeat FILE``) instead of opening a zenoh session."""
    if not path:
        return None
    done = threading.Event()
    target = Path(path)

    def beat() -> None:
        while not done.wait(HEARTBEAT_PERIOD_S):
            if node.healthy():
                try:
                    tmp = target.with_name(target.name + ".tmp")
                    tmp.write_text(f"{node.name} {time.time():.3f}\n")
                    os.replace(tmp, target)
                except OSError:
                    pass  # a full or read-only /tmp: the healthcheck reports it (stale file)

    threading.Thread(target=beat, name="heartbeat", daemon=True).start()
    return done


def service_main(
    name: str,
    argv: Sequence[str] | None,
    configure: Callable[[argparse.ArgumentParser], None],
    run: Callable[[ServiceConfig, Node, threading.Event], int],
    *,
    options: Callable[[argparse.Namespace], object] | None = None,
) -> int:
    """Parse options, open the node, run; user errors are one line and exit code 2.

    ``run`` gets the typed `ServiceConfig` (``options(args)``, the service's own options, in its
    ``options`` field: built inside the node's block, where ``run`` starts). It must call
    ``node.announce()`` once its subscribers are declared (ready to receive).
    """
    parser = ServiceParser(prog=f"mada-{name}", description=f"the mada {name} service")
    add_service_options(parser)
    configure(parser)
    args = parser.parse_args(argv)
    stop = threading.Event()
    restore = install_signal_handlers(stop)
    try:
        with Node(name, Keys(args.robot), zenoh_config_from_args(args), announce=False) as node:
            beat = _start_heartbeat(node, os.environ.get(HEARTBEAT_ENV, ""))
            try:
                return run(ServiceConfig.from_args(name, args, options), node, stop)
            finally:
                if beat is not None:
                    beat.set()
    except UserInputError as exc:
        sys.stderr.write(f"mada-{name}: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    finally:
        restore()
