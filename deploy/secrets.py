"""Per-run credentials and the router's access control (``fcoord keys``; made by ``fcoord
deploy`` and ``fcoord run`` unless ``--insecure``).

Zenoh user/password authentication, not mutual TLS: it needs no new dependency and no
certificate handling, each agent's session is refused unless it names a user of the run's
dictionary with that user's password, and the access-control subjects are those
usernames.  What it does not give is encryption: across machines, put the links in TLS
(Zenoh's ``tls/`` endpoints) or a VPN; here everything runs on 127.0.0.1.

Layout (what a tool can rely on)::

    RUN/secrets/router/zenoh.json5    the router's config: listen, users, access control
    RUN/secrets/router/users.txt      user:password, one per line (the dictionary)
    RUN/secrets/<name>/zenoh.json5    a complete Zenoh client config for agent <name>
                                      (endpoint, credentials); <name> also "operator"

Access control (default deny): every member may subscribe to and query anything under
``fcoord/<team>/``, and is delivered anything there; it may *publish* (put, delete,
liveliness token, queryable, reply) only under its own prefix ``fcoord/<team>/<name>/``;
the robots that may manage (the first manager and its standbys) also under ``manager/``,
the world under ``world/``, the base station under ``base/``, and the operator (and the
launcher, which speaks as the operator) under ``operator/`` and on ``world/control``.
Zenoh drops a denied message silently: the publisher is not told.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.coordination.team import TeamConfig, managing_robots
from protocol.signing import Signing, new_key

PUBLISH = ["put", "delete", "declare_queryable", "reply", "liveliness_token"]
READ = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]
DELIVER = ["put", "delete", "reply", "query", "declare_subscriber", "declare_queryable",
           "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]  # fmt: skip
OPERATOR = "operator"
HOST = "host"
"""The one Zenoh identity of a process hosting agents as tasks (``--hosting tasks``): its
agents share one session, so the router tells them apart only as one trust domain; it may
publish anywhere under the team.  Each agent still signs with its own key."""


@dataclass(frozen=True, slots=True)
class Secrets:
    root: Path  # RUN/secrets

    def client(self, name: str) -> Path:
        return self.root / name / "zenoh.json5"

    @property
    def router(self) -> Path:
        return self.root / "router" / "zenoh.json5"


def agent_names(team: TeamConfig, host: bool = False) -> list[str]:
    return [r.name for r in team.robots] + ["world", "base", OPERATOR] + ([HOST] if host else [])


def publish_prefixes(team: TeamConfig, team_id: str, name: str) -> list[str]:
    """Where ``name`` may publish."""
    p = f"fcoord/{team_id}"
    out = [f"{p}/{name}/**"]
    if name in managing_robots(team):
        out.append(f"{p}/manager/**")
    if name == OPERATOR:
        out.append(f"{p}/world/control")
    if name == HOST:
        out = [f"{p}/**"]
    return out


def access_control(team: TeamConfig, team_id: str, host: bool = False) -> dict[str, Any]:
    names = agent_names(team, host)
    p = f"fcoord/{team_id}"
    rules: list[dict[str, Any]] = [
        {"id": "read", "messages": READ, "flows": ["ingress"], "permission": "allow",
         "key_exprs": [f"{p}/**"]},
        {"id": "deliver", "messages": DELIVER, "flows": ["egress"], "permission": "allow",
         "key_exprs": [f"{p}/**"]},
    ]  # fmt: skip
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = [{"rules": ["read", "deliver"], "subjects": []}]
    for n in names:
        subjects.append({"id": f"s-{n}", "usernames": [n]})
        policies[0]["subjects"].append(f"s-{n}")
        rules.append({"id": f"own-{n}", "messages": PUBLISH, "flows": ["ingress"],
                      "permission": "allow",
                      "key_exprs": publish_prefixes(team, team_id, n)})  # fmt: skip
        policies.append({"rules": [f"own-{n}"], "subjects": [f"s-{n}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}  # fmt: skip


def client_config(endpoint: str, user: str, password: str) -> dict[str, Any]:
    return {"mode": "client", "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"user": user, "password": password}}}}  # fmt: skip


def make_secrets(
    team: TeamConfig, team_id: str, out: Path, endpoint: str,
    listen: Sequence[str] | None = None, host: bool = False,
) -> Secrets:  # fmt: skip
    """Write a run's credentials and router config under ``out`` (``RUN/secrets``);
    ``host``: also the :data:`HOST` identity, for agents hosted as tasks."""
    s = Secrets(out)
    users = {n: secrets.token_urlsafe(18) for n in agent_names(team, host)}
    (out / "router").mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    dictionary = out / "router" / "users.txt"
    _private(dictionary, "".join(f"{u}:{pw}\n" for u, pw in users.items()))
    router = {
        "mode": "router",
        "listen": {"endpoints": list(listen or [endpoint])},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": "router", "password": secrets.token_urlsafe(18),
                                          "dictionary_file": str(dictionary)}}},
        "access_control": access_control(team, team_id, host),
    }  # fmt: skip
    _private(s.router, json.dumps(router, indent=1) + "\n")
    for name, pw in users.items():
        (out / name).mkdir(exist_ok=True)
        _private(s.client(name), json.dumps(client_config(endpoint, name, pw), indent=1) + "\n")
    # Signing keys (Ed25519) for those whose messages others obey; every agent gets the
    # public keys (protocol.signing).
    public: dict[str, str] = {}
    for name in signers(team):
        priv, pub = new_key()
        _private(out / name / "sign.key", priv.hex() + "\n")
        public[name] = pub.hex()
    for name in users:
        (out / name / "signers.json").write_text(json.dumps(public, indent=1) + "\n",
                                                 encoding="utf-8")  # fmt: skip
    return s


def signers(team: TeamConfig) -> list[str]:
    """Who signs: the robots that may manage, the base station and the operator."""
    return [*managing_robots(team), "base", OPERATOR]


def load_signing(client_config_path: Path, name: str) -> Signing | None:
    """The signing material beside ``RUN/secrets/<name>/zenoh.json5`` (None: there is none,
    an insecure or older run)."""
    d = client_config_path.parent
    pub_file = d / "signers.json"
    if not pub_file.is_file():
        return None
    try:
        public = {n: bytes.fromhex(h) for n, h in json.loads(pub_file.read_text()).items()}
        key = d / "sign.key"
        private = bytes.fromhex(key.read_text().strip()) if key.is_file() else None
        return Signing(name, private, public)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{d}: unreadable signing keys: {exc}") from None


def _private(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def credentials(path: Path) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...]]:
    """A client config written here, as (endpoints, extra (KEY, JSON5 VALUE) pairs) for
    :func:`protocol.runtime.session.zenoh_config`; ``ValueError`` naming the file."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        endpoints = tuple(doc["connect"]["endpoints"])
        usrpwd = doc["transport"]["auth"]["usrpwd"]
        auth = {"user": str(usrpwd["user"]), "password": str(usrpwd["password"])}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a client config written by fcoord keys: {exc}") from None
    return endpoints, (("transport/auth/usrpwd", json.dumps(auth)),)
