"""Crash and restart without losing state (``--state-dir``): a write-ahead step log and snapshots.

A lockstep service is a deterministic function of its inputs: its state after step k follows
from its state after step k-1 and the messages of step k. With ``--state-dir DIR`` each service
keeps, in ``DIR/<mission_id>/``:

- ``<service>.wal``, the step log (format 2): ``MADAWAL2``, then records ``length, CRC-32 of the
  payload, step, CRC-32 of these 16 bytes`` + msgpack payload. The first record (step -1) is the
  header (format, service, mission id, configuration fingerprint); after a snapshot of step j the
  log starts again with the header and a base record (step -2, ``{"base_step": j}``) naming the
  snapshot it continues. Before it processes step k, the service appends everything that enters its
  state at step k (the input messages, re-encoded with the wire codec, and any restored
  ObservedSnapshot). A kill in the middle of an append leaves a *torn* last record (fewer bytes
  than its header, or a payload that runs past the end of the file): it is cut off on load. Any
  other damage (a CRC that does not match a complete header or payload) is refused with one line,
  never silently dropped.
- ``<service>.snap``, a snapshot of the service's whole state after some step j (format 3):
  ``MADASNP3``, a msgpack header (format, service, mission id, fingerprint, step, snapshot format),
  an HMAC-SHA256 of everything else under the *state key*, and the state: the msgpack of the
  service's ``state()`` dict (`common.state_codec`: plain values and numpy arrays as
  ``[dtype, shape, bytes]`` with the dtype from an allow-list). Each stage writes its own versioned
  dict (``v``) and reads it back with ``restore(state)`` on a stage the restarted process built from
  its own set-up, so nothing of the set-up (offline plan, map, target) is written and nothing in a
  snapshot can run code, even for someone who has the key; an unknown version or a field of the
  wrong type, dtype or shape is refused with one line (`resume`). The HMAC stays for integrity: the
  key is kept outside the state folder (``--state-key FILE`` / ``MADA_STATE_KEY_FILE``, default
  ``~/.config/mada/state.key``, created with mode 0600 on first use) and checked before the state is
  parsed. Written to a temporary file and ``os.replace``d (a kill mid-write leaves the previous
  snapshot). It is taken once the steps since the last one cost ``snapshot_s`` seconds of
  computation (which bounds the replay on restart) or the log grew past ``snapshot_log_bytes``.
  A snapshot of format 2 (the pickled stage objects of earlier versions) is refused with one line:
  delete the state folder, or start a fresh mission.

On start ``StateStore.load`` gives the snapshot and the steps logged after it; the service
replays them through the same stage code (nothing published, nothing recorded) and goes on after
the last one. The replayed state is the killed process's state bit for bit, so the step the
simulator resends is answered with the same messages and the mission continues as if nothing
had happened (``tests/test_restart.py`` compares with the uninterrupted in-process run). A log
that continues a snapshot that is missing (or older than the one it names), or a snapshot without
its log, is refused with one line: the service never resumes on a state other than the one it had.

Why a log and not a snapshot of every step: a snapshot of the planner on `small` is ~1 MB (its
observed map, tried discs, FMM front and recent outputs) and takes ~3 ms to write; a step record is
a few kB and costs a fraction of a millisecond (figures in docs/reliability.md).

The files survive a process crash (kill -9: written data is in the page cache). They are not
fsynced: a power cut may lose the last steps.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import math
import os
import struct
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack

from common import messages as m
from common import state_codec as sc
from common.errors import UserInputError

FORMAT = 2  # of the step log (and of the state files' header)
SNAP_FORMAT = 3  # of the snapshot: 2 was a pickle, 3 the msgpack of `state()` dicts
_MAGIC = b"MADAWAL2"
_SNAP_MAGIC = b"MADASNP3"
_OLD_SNAP_MAGICS = (b"MADASNP2",)  # pickled snapshots: refused, never read
_REC = struct.Struct("<IIqI")  # payload length, CRC-32 of the payload, step, CRC-32 of the first 16 bytes
_LEN = struct.Struct("<I")
_BASE_STEP = -2  # the record naming the snapshot a log continues
_KEY_BYTES = 32
KEY_ENV = "MADA_STATE_KEY_FILE"


@dataclass(frozen=True)
class StateConfig:
    """Where and how often a service keeps its state."""

    state_dir: Path
    snapshot_s: float = 2.0  # compute seconds of logged steps between snapshots (bounds the replay)
    snapshot_log_bytes: int = 64 * 2**20  # ... or this much log, bytes
    key_file: Path | None = None  # the snapshots' signing key (outside state_dir); None: default_key_file()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.snapshot_s) and self.snapshot_s >= 0):
            raise UserInputError(f"--snapshot-s must be a number >= 0, got {self.snapshot_s!r}")
        if self.snapshot_log_bytes < 1:
            raise UserInputError(f"snapshot_log_bytes must be >= 1, got {self.snapshot_log_bytes!r}")


@dataclass(frozen=True, eq=False)
class Resume:
    """What a restarted service finds: a snapshot (or none) and the steps logged after it."""

    state: dict | None  # the snapshot's state (a `state()` dict of plain data), None without a snapshot
    snapshot_step: int  # step of the snapshot, -1 without one
    records: list[tuple[int, dict]]  # (step, record) logged after the snapshot, in order

    @property
    def last_step(self) -> int:
        return self.records[-1][0] if self.records else self.snapshot_step


def default_key_file() -> Path:
    """``$MADA_STATE_KEY_FILE``, else ``$XDG_CONFIG_HOME/mada/state.key`` (``~/.config/...``)."""
    if os.environ.get(KEY_ENV):
        return Path(os.environ[KEY_ENV])
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "mada" / "state.key"


def load_key(key_file: Path, state_dir: Path) -> bytes:
    """The state key (created, 32 random bytes, mode 0600, when missing); never inside ``state_dir``."""
    key_file = Path(key_file)
    try:
        inside = key_file.resolve().is_relative_to(Path(state_dir).resolve())
    except OSError:
        inside = False
    if inside:
        raise UserInputError(f"the state key {key_file} must not lie inside the state folder {state_dir} "
                             "(whoever can write the folder could then sign snapshots)")
    try:
        if not key_file.exists():
            key_file.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(key_file, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "wb") as f:
                f.write(os.urandom(_KEY_BYTES))
        key = key_file.read_bytes()
    except FileExistsError:  # another service created it at the same moment
        key = key_file.read_bytes()
    except OSError as exc:
        raise UserInputError(f"cannot read or create the state key {key_file}: {_why(exc)}") from None
    if len(key) < 16:
        raise UserInputError(f"the state key {key_file} is too short ({len(key)} bytes, at least 16)")
    return key


def fingerprint(config_json: str) -> str:
    """A short digest of the resolved mission configuration (a state dir belongs to one)."""
    return hashlib.sha256(config_json.encode()).hexdigest()[:16]


def pack_messages(msgs: Mapping[str, m.Message]) -> dict[str, bytes]:
    """Messages as wire bytes, for a step record."""
    return {name: m.encode(msg) for name, msg in msgs.items()}


def unpack_messages(raw: Mapping[str, bytes], types: Mapping[str, type]) -> dict[str, Any]:
    """The messages of a step record (the names of ``types`` that it holds)."""
    return {name: m.decode(raw[name], t) for name, t in types.items() if name in raw}


def pack_cache(cache: Mapping[int, Any], encode: Callable[[Any], Any]) -> list:
    """A service's recent outputs (step -> output) as ``[[step, encode(output)], ...]``, for its state."""
    return [[int(k), encode(out)] for k, out in cache.items()]


def unpack_cache(state: Mapping[str, Any], where: str, decode: Callable[[Any], Any]) -> dict[int, Any]:
    """The outputs of `pack_cache` (``state["cache"]``); a `StateError` for a malformed one."""
    rows = sc.sequence(state, "cache", where)
    out: dict[int, Any] = {}
    for row in rows:
        if not (isinstance(row, list) and len(row) == 2 and type(row[0]) is int):
            raise sc.StateError(f"{where}.cache: expected [[step, output], ...]")
        try:
            out[row[0]] = decode(row[1])
        except (m.MessageError, TypeError, ValueError, KeyError) as exc:
            raise sc.StateError(f"{where}.cache: the stored output of step {row[0]} is not valid ({exc})") \
                from None
    return out


def read_last(state: Mapping[str, Any], where: str) -> dict:
    """``state["last"]``: the stamp and step of a service's newest update."""
    last, where = sc.mapping(state, "last", where), f"{where}.last"
    return {"stamp_s": sc.number(last, "stamp_s", where), "step": sc.integer(last, "step", where)}


def resume_joiner(joiner: Any, last_step: int) -> None:
    """Make a lockstep ``StepJoiner`` continue after ``last_step`` (older steps are duplicates)."""
    joiner.resume_after(int(last_step))


class StateStore:
    """The step log and the snapshot of one service of one mission."""

    def __init__(
        self,
        cfg: StateConfig,
        mission_id: str,
        service: str,
        *,
        fingerprint: str,
    ) -> None:
        if not mission_id or "/" in mission_id or mission_id in (".", ".."):
            raise UserInputError(f"mission id {mission_id!r} cannot name a state folder")
        self.cfg = cfg
        self.service = service
        self.mission_id = mission_id
        self.folder = Path(cfg.state_dir) / mission_id
        self.wal_path = self.folder / f"{service}.wal"
        self.snap_path = self.folder / f"{service}.snap"
        self._key = load_key(cfg.key_file if cfg.key_file is not None else default_key_file(), cfg.state_dir)
        self._header = {"format": FORMAT, "service": service, "mission_id": mission_id,
                        "fingerprint": fingerprint}
        self._fd: int | None = None
        self._head_len = 0
        self._since_s = 0.0  # compute time of the steps logged since the last snapshot
        self._log_bytes = 0
        self._bytes_mark = 0  # log size at the last failed snapshot
        self.snapshots = 0  # snapshots written by this process

    # -- start -----------------------------------------------------------------------------
    def load(self) -> Resume | None:
        """Open the store; the stored state of this mission, or None on a fresh start."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserInputError(f"cannot create the state folder {self.folder}: {_why(exc)}") from None
        had_log = self.wal_path.exists()
        snap = self._load_snapshot()
        base, records = self._open_log()
        if snap is not None and not had_log:
            raise UserInputError(f"the step log {self.wal_path} is missing next to the snapshot "
                                 f"{self.snap_path}; delete the folder {self.folder} to start afresh")
        if base is not None and (snap is None or snap[1] < base):
            what = "missing" if snap is None else f"older (step {snap[1]})"
            raise UserInputError(f"the step log {self.wal_path} continues the snapshot of step {base}, "
                                 f"which is {what}; delete the folder {self.folder} to start afresh")
        if snap is None and not records:
            return None
        state, snap_step = snap if snap is not None else (None, -1)
        return Resume(state, snap_step, [(k, r) for k, r in records if k > snap_step])

    def _check_header(self, header: Any, path: Path) -> None:
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise UserInputError(f"{path} is not a mada state file of format {FORMAT}")
        if header != self._header:
            raise UserInputError(
                f"{path} belongs to another mission configuration or service ({header.get('service')}, "
                f"{header.get('fingerprint')}); delete it or use another --mission-id"
            )

    def _load_snapshot(self) -> tuple[dict, int] | None:
        if not self.snap_path.exists():
            return None
        try:
            data = self.snap_path.read_bytes()
        except OSError as exc:
            raise UserInputError(f"cannot read the snapshot {self.snap_path}: {_why(exc)}") from None
        start = len(_SNAP_MAGIC) + _LEN.size
        if data[: len(_SNAP_MAGIC)] in _OLD_SNAP_MAGICS:
            raise UserInputError(
                f"{self.snap_path} is a snapshot of format 2 (pickled objects), which this version no longer "
                f"reads; delete the state folder {self.folder} (or start a fresh mission)"
            )
        if len(data) < start or data[: len(_SNAP_MAGIC)] != _SNAP_MAGIC:
            raise UserInputError(f"{self.snap_path} is not a mada snapshot of format {SNAP_FORMAT}")
        (n,) = _LEN.unpack_from(data, len(_SNAP_MAGIC))
        mac_at = start + n
        if len(data) < mac_at + hashlib.sha256().digest_size:
            raise UserInputError(f"the snapshot {self.snap_path} is truncated")
        mac_end = mac_at + hashlib.sha256().digest_size
        signed = data[:mac_at] + data[mac_end:]
        # the signature first (integrity): a snapshot this key did not sign is not even parsed
        if not hmac.compare_digest(data[mac_at:mac_end], _mac(self._key, signed)):
            raise UserInputError(
                f"the snapshot {self.snap_path} is not signed with this machine's state key; refusing to "
                "load it (it was damaged, or written by someone else); delete it to start afresh"
            )
        try:
            header = msgpack.unpackb(data[start:mac_at], raw=False)
        except Exception:
            header = None
        self._check_header(header.get("header") if isinstance(header, dict) else None, self.snap_path)
        if header.get("snapshot_format") != SNAP_FORMAT or type(header.get("step")) is not int:
            raise UserInputError(f"{self.snap_path} is not a mada snapshot of format {SNAP_FORMAT}; delete "
                                 f"the state folder {self.folder} to start afresh")
        try:
            state = sc.unpack(data[mac_end:])  # plain values and arrays of listed dtypes only
        except sc.StateError as exc:
            raise UserInputError(f"cannot read the snapshot {self.snap_path} ({exc}); delete the state "
                                 f"folder {self.folder} to start afresh") from None
        return state, int(header["step"])

    def _open_log(self) -> tuple[int | None, list[tuple[int, dict]]]:
        """(the snapshot step the log continues or None, the step records); the log opened to append."""
        head = msgpack.packb(self._header, use_bin_type=True)
        head_rec = _MAGIC + _record(-1, head)
        records: list[tuple[int, dict]] = []
        base: int | None = None
        good = 0
        if self.wal_path.exists():
            try:
                data = self.wal_path.read_bytes()
            except OSError as exc:
                raise UserInputError(f"cannot read the step log {self.wal_path}: {_why(exc)}") from None
            if len(data) >= len(_MAGIC) and data[: len(_MAGIC)] != _MAGIC:
                raise UserInputError(f"{self.wal_path} is not a mada step log of format {FORMAT}")
            pos, first, n_rec = len(_MAGIC), True, 0
            while pos + _REC.size <= len(data):
                n, crc, step, head_crc = _REC.unpack_from(data, pos)
                if zlib.crc32(data[pos : pos + 16]) != head_crc:
                    raise self._damaged(pos, n_rec, "a record header")
                payload = data[pos + _REC.size : pos + _REC.size + n]
                if len(payload) < n:
                    break  # the append a kill interrupted: cut off below
                if zlib.crc32(payload) != crc:
                    raise self._damaged(pos, n_rec, "a record")
                try:
                    rec = msgpack.unpackb(payload, raw=False)
                except Exception:
                    raise self._damaged(pos, n_rec, "a record's msgpack") from None
                pos += _REC.size + n
                n_rec += 1
                if first:
                    self._check_header(rec, self.wal_path)
                    first = False
                elif step == _BASE_STEP:
                    if not isinstance(rec, dict) or type(rec.get("base_step")) is not int:
                        raise self._damaged(pos, n_rec, "the base record")
                    base = rec["base_step"]
                elif not isinstance(rec, dict):
                    raise self._damaged(pos, n_rec, "a step record")
                else:
                    records.append((int(step), rec))
                good = pos
            if first:  # not even a complete header: start the log again
                good = 0
        try:
            self._fd = os.open(self.wal_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            os.ftruncate(self._fd, good)
            if good == 0:
                _write_all(self._fd, head_rec)
                good = len(head_rec)
        except OSError as exc:
            raise UserInputError(f"cannot write the step log {self.wal_path}: {_why(exc)}") from None
        self._head_len = len(head_rec)
        self._log_bytes = good - self._head_len
        return base, records

    def _damaged(self, pos: int, n_rec: int, what: str) -> UserInputError:
        return UserInputError(
            f"the step log {self.wal_path} is damaged at byte {pos} ({what} after {n_rec} good ones does "
            f"not match its CRC); refusing to resume on a shortened log: delete the folder {self.folder} "
            "to start afresh"
        )

    # -- running -----------------------------------------------------------------------------
    def log_step(self, step: int, record: Mapping[str, Any]) -> None:
        """Append the record of ``step`` (write-ahead: before the step changes the state)."""
        if self._fd is None:
            raise RuntimeError("StateStore.load must be called before logging")
        payload = msgpack.packb(dict(record), use_bin_type=True)
        try:
            _write_all(self._fd, _record(int(step), payload))
        except OSError as exc:  # e.g. the disk is full: a restart could not resume, so stop here
            raise UserInputError(f"cannot append to the step log {self.wal_path}: {_why(exc)}") from None
        self._log_bytes += _REC.size + len(payload)

    def step_done(
        self, step: int, compute_s: float, state: Callable[[], Mapping[str, Any]],
        log: Callable[[str], None] | None = None,
    ) -> bool:
        """Count a processed step; snapshot ``state()`` (a dict of plain data) when one is due. True if
        it wrote one.

        A snapshot that cannot be written (e.g. a full disk) is reported through ``log`` and tried
        again later: the log alone still restores the state.
        """
        self._since_s += max(0.0, compute_s)
        grown = self._log_bytes - self._bytes_mark
        if self._since_s < self.cfg.snapshot_s and grown < self.cfg.snapshot_log_bytes:
            return False
        try:
            self.snapshot(step, state())
        except OSError as exc:
            self._since_s, self._bytes_mark = 0.0, self._log_bytes  # try again after another budget
            if log is not None:
                log(f"cannot write the snapshot {self.snap_path}: {_why(exc)} (the step log still "
                    "holds the state)")
            return False
        return True

    def snapshot(self, step: int, state: Mapping[str, Any]) -> None:
        """Write the state (a `state()` dict) after ``step`` atomically, then empty the log."""
        tmp = self.snap_path.with_name(f"{self.snap_path.name}.tmp")
        body = sc.pack(state)
        head = msgpack.packb({"header": self._header, "step": int(step), "snapshot_format": SNAP_FORMAT},
                             use_bin_type=True)
        prefix = _SNAP_MAGIC + _LEN.pack(len(head)) + head
        with open(tmp, "wb") as f:
            f.write(prefix)
            f.write(_mac(self._key, prefix + body))
            f.write(body)
        os.replace(tmp, self.snap_path)  # a kill before this line leaves the previous snapshot
        if self._fd is not None:
            os.ftruncate(self._fd, self._head_len)  # records <= step are skipped on load anyway
            base = msgpack.packb({"base_step": int(step)}, use_bin_type=True)
            _write_all(self._fd, _record(_BASE_STEP, base))  # the log now continues this snapshot
        self._since_s = 0.0
        self._log_bytes = self._bytes_mark = 0
        self.snapshots += 1

    def close(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None


def _record(step: int, payload: bytes) -> bytes:
    head = struct.pack("<IIq", len(payload), zlib.crc32(payload), step)
    return head + _LEN.pack(zlib.crc32(head)) + payload


def _mac(key: bytes, data: bytes) -> bytes:
    return hmac.new(key, data, hashlib.sha256).digest()


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def open_store(cfg: StateConfig | None, mission_id: str, service: str, setup: Any) -> StateStore | None:
    """The state store of a service of the mission ``setup`` (None without a state config)."""
    if cfg is None:
        return None
    return StateStore(cfg, mission_id, service, fingerprint=fingerprint(setup.cfg.to_json()))


def resume(store: StateStore | None, fresh: Any, log: Callable[[str], None]) -> tuple[Any, Resume | None]:
    """The service state to run with: ``fresh``, or ``fresh`` restored to the snapshot, then the logged
    steps replayed.

    ``fresh`` (built from the set-up) must have ``restore(state)``, which takes the dict its
    ``state()`` gave (a `StateError` for one it cannot read), and ``replay(step, record)``, which
    applies a logged step exactly as the running service did.
    """
    if store is None:
        return fresh, None
    import time

    found = store.load()
    if found is None:
        return fresh, None
    t0 = time.perf_counter()
    state = fresh
    if found.state is not None:
        try:
            state.restore(found.state)
        except Exception as exc:  # a state of another layout, or one a foreign hand wrote: one line
            why = str(exc) if isinstance(exc, sc.StateError) else f"{type(exc).__name__}: {exc}"
            raise UserInputError(f"cannot restore the snapshot {store.snap_path} ({why}); delete the state "
                                 f"folder {store.folder} to start afresh") from None
    for k, record in found.records:
        try:
            state.replay(k, record)
        except Exception as exc:  # a log of other code, or one a foreign hand wrote: one line
            raise UserInputError(f"cannot replay step {k} of the step log {store.wal_path} "
                                 f"({type(exc).__name__}: {exc}); delete the folder {store.folder} "
                                 "to start afresh") from None
    log(
        f"resumed from step {found.last_step} (snapshot of step {found.snapshot_step}, "
        f"{len(found.records)} logged steps replayed in {time.perf_counter() - t0:.2f} s)"
    )
    return state, found


# -- which mission: new, or the one a crash interrupted --------------------------------------
MARKER = "current-mission.json"  # DIR/current-mission.json: the mission owner's last mission


@dataclass(frozen=True)
class MissionChoice:
    mission_id: str
    why: str  # one line for the log


def read_marker(state_dir: Path) -> dict | None:
    """``{"mission_id", "state": "running" | "ended", "end_reason"}`` or None."""
    import json

    try:
        data = json.loads((Path(state_dir) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("mission_id"), str):
        return None
    return data


def write_marker(state_dir: Path, mission_id: str, state: str, end_reason: str | None = None) -> None:
    """Record the mission owner's mission (atomically: a kill mid-write leaves the previous one)."""
    import json

    folder = Path(state_dir)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / (MARKER + ".tmp")
    tmp.write_text(json.dumps({"mission_id": mission_id, "state": state, "end_reason": end_reason}) + "\n")
    os.replace(tmp, folder / MARKER)


def choose_mission(state_dir: Path | None, requested: str | None, *, resume: bool,
                   new_id: Callable[[], str]) -> MissionChoice:
    """The mission the owner (simulator) runs now.

    - ``requested`` (``--mission-id``): that one, resumed if its state exists; refused when the
      marker says it already ended (running it again would only replay it);
    - else, without ``resume``: the marker's mission if it is still ``running`` (the owner died
      without ending it: a crash, so docker's restart resumes it), otherwise a new mission;
    - else (``--resume``, ``MADA_RESUME=1``): the marker's mission if it is running or was
      ``stopped`` (Ctrl-C, ``docker compose stop``); an error when it ended otherwise or when
      there is none.
    """
    marker = read_marker(state_dir) if state_dir is not None else None
    if requested:
        if marker is not None and marker["mission_id"] == requested and marker.get("state") == "ended" \
                and marker.get("end_reason") != "stopped":
            raise UserInputError(
                f"mission {requested} already ended ({marker.get('end_reason')}); give a new --mission-id "
                "(or none: a new mission)"
            )
        return MissionChoice(requested, f"mission {requested} (--mission-id)")
    if resume:
        if state_dir is None:
            raise UserInputError("--resume needs --state-dir (MADA_STATE_DIR)")
        if marker is None:
            raise UserInputError(f"--resume: no mission to resume in {state_dir}")
        mid, state, why = marker["mission_id"], marker.get("state"), marker.get("end_reason")
        if state == "ended" and why != "stopped":
            raise UserInputError(f"--resume: the last mission {mid} ended ({why}); nothing to resume")
        return MissionChoice(mid, f"mission {mid} resumed on request (it was {why or state})")
    if marker is not None and marker.get("state") == "running":
        mid = marker["mission_id"]
        return MissionChoice(mid, f"mission {mid} resumed: its simulator stopped without ending it")
    mid = new_id()
    return MissionChoice(mid, f"new mission {mid}")
