"""The router's access control for one robot, and the per-run credentials of `mada up --realtime`.

``config/router-acl.json5`` is a template: every rule on a mada key names the robot as ``@ROBOT@``
(``mada/@ROBOT@/cmd_vel``). ``@ROBOT@`` is a verbatim key chunk that no robot name (common/keys.py
allows letters, digits, ``_`` and ``-``) and no ``*`` matches, so the file loaded as it is allows
no mada key at all. ``render_acl(robot)`` replaces it with a checked robot name; the router of
docker-compose.yml does the same with ``sed`` and ``MADA_ROBOT`` when it starts. A follower of that
router may then put ``mada/<robot>/cmd_vel`` and nothing under another robot's namespace.

``RunAccess`` is how `mada up` runs its router and how each service joins it:

- real time (``protected``): a folder of ``tempfile.mkdtemp`` (0700, removed at the end) holds a
  users dictionary with one random password per service, one ``<service>.json5`` credentials
  file each (0600) and the rendered ACL; the router authenticates every session and applies the
  ACL, and each service is a zenoh *client* with its own user (a peer would reach the others
  directly, around the router's rules). A local process without a password cannot join, and with
  one it cannot write what its service does not;
- lockstep: the router is plain and the services are peers listening on loopback only (as before:
  the lockstep equivalence and timing rest on direct peer links).
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import tempfile
from pathlib import Path

from common.errors import UserInputError
from common.keys import Keys
from services.runtime import ZenohConfig, loopback_endpoint

ROBOT_PLACEHOLDER = "@ROBOT@"
USERS_FILE = "/run/secrets/zenoh_users"  # the template's dictionary file (the compose secret)
ACL_TEMPLATE = Path(__file__).resolve().parents[2] / "config" / "router-acl.json5"


def render_acl(robot: str, dictionary_file: Path | None = None, template: Path = ACL_TEMPLATE) -> str:
    """The router ACL of ``template`` for ``robot`` (and, if given, another users dictionary file)."""
    Keys(robot)  # a valid robot name: one key chunk, no wildcard
    try:
        text = template.read_text()
    except OSError as exc:
        raise UserInputError(f"cannot read the router ACL template {template}: {exc.strerror}") from None
    if ROBOT_PLACEHOLDER not in text:
        raise UserInputError(f"{template} names no {ROBOT_PLACEHOLDER}: not a per-robot ACL template")
    text = text.replace(ROBOT_PLACEHOLDER, robot)
    if dictionary_file is not None:
        quoted = json.dumps(USERS_FILE)
        if text.count(quoted) != 1:
            raise UserInputError(f"{template} must name the users dictionary {quoted} once")
        text = text.replace(quoted, json.dumps(str(dictionary_file)))
    return text


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def credentials_json5(user: str, password: str) -> str:
    """A zenoh config that authenticates as ``user`` (the services' ``--zenoh-config``)."""
    return json.dumps({"transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}) + "\n"


class RunAccess:
    """`mada up`'s router configuration and each service's way in (see the module docstring)."""

    def __init__(self, robot: str, services: tuple[str, ...], protected: bool) -> None:
        self.robot = robot
        self.services = tuple(services)
        self.protected = protected
        self.folder: Path | None = None

    def __enter__(self) -> RunAccess:
        if not self.protected:
            return self
        Keys(self.robot)  # checked before anything is written
        self.folder = Path(tempfile.mkdtemp(prefix="mada-up-access-"))  # 0700, this user's only
        try:
            users = self.folder / "users.txt"
            acl = render_acl(self.robot, users)
            passwords = {name: secrets.token_hex(24) for name in self.services}
            _write_private(users, "".join(f"{u}:{p}\n" for u, p in passwords.items()))
            for name, password in passwords.items():
                _write_private(self.folder / f"{name}.json5", credentials_json5(name, password))
            _write_private(self.folder / "router-acl.json5", acl)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Remove the credentials (the services read them when they open their session)."""
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)
            self.folder = None

    def router_config(self, endpoint: str) -> ZenohConfig:
        """The launcher's router: on ``endpoint`` only; with the robot's ACL when protected."""
        if self.folder is None:
            return ZenohConfig(mode="router", listen=(endpoint,))
        acl = str(self.folder / "router-acl.json5")
        return ZenohConfig(mode="router", listen=(endpoint,), config_file=acl)

    def service_argv(self, name: str) -> list[str]:
        """How service ``name`` joins: a client with its own user, or a peer listening on loopback."""
        if self.folder is None:
            # zenoh's default listener, tcp/[::]:0, is every interface: the peers gossip these
            # locators and connect to each other directly, on loopback only
            return ["--listen", loopback_endpoint(0)]
        return ["--zenoh-mode", "client", "--zenoh-config", str(self.folder / f"{name}.json5")]
