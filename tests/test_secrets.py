"""Per-run credentials and access control (deploy.secrets), without a router."""

from __future__ import annotations

import json
import stat
from pathlib import Path

from agents.coordination import load_default_team
from deploy.cli import main
from deploy.secrets import access_control, credentials, load_signing, make_secrets

TEAM = load_default_team()


def test_each_agent_gets_a_private_client_config_and_the_router_a_dictionary(
    tmp_path: Path,
) -> None:
    s = make_secrets(TEAM, "alpha", tmp_path / "secrets", "tcp/127.0.0.1:7999")
    names = [r.name for r in TEAM.robots] + ["world", "base", "operator"]
    users = (tmp_path / "secrets" / "router" / "users.txt").read_text().split()
    assert [u.split(":")[0] for u in users] == names
    assert len({u.split(":")[1] for u in users}) == len(names)  # one password each
    for n in names:
        mode = stat.S_IMODE(s.client(n).stat().st_mode)
        assert mode == 0o600, (n, oct(mode))
        endpoints, auth = credentials(s.client(n))
        assert endpoints == ("tcp/127.0.0.1:7999",)
        assert json.loads(auth[0][1])["user"] == n
    router = json.loads(s.router.read_text())
    assert router["access_control"]["default_permission"] == "deny"
    # signers hold a key; everyone knows the signers' public keys
    assert load_signing(s.client("gm"), "gm").private is not None  # type: ignore[union-attr]
    d1 = load_signing(s.client("d1"), "d1")
    assert d1 is not None and d1.private is None
    assert set(d1.public) == {"gm", "gm2", "base", "operator"}


def test_access_control_lets_each_publish_only_its_own() -> None:
    acl = access_control(TEAM, "alpha")
    own = {r["id"][4:]: r["key_exprs"] for r in acl["rules"] if r["id"].startswith("own-")}
    assert own["d1"] == ["fcoord/alpha/d1/**"]
    assert own["gm"] == ["fcoord/alpha/gm/**", "fcoord/alpha/manager/**"]
    assert own["gm2"] == ["fcoord/alpha/gm2/**", "fcoord/alpha/manager/**"]
    assert own["operator"] == ["fcoord/alpha/operator/**", "fcoord/alpha/world/control"]
    assert own["world"] == ["fcoord/alpha/world/**"]
    read = next(r for r in acl["rules"] if r["id"] == "read")
    assert read["flows"] == ["ingress"] and "put" not in read["messages"]


def test_keys_command_writes_the_layout(tmp_path: Path, capsys: object) -> None:
    assert main(["keys", "--out", str(tmp_path / "k"), "--team-id", "beta"]) == 0
    assert (tmp_path / "k" / "router" / "zenoh.json5").is_file()
    assert (tmp_path / "k" / "operator" / "zenoh.json5").is_file()
    assert "fcoord/beta/" in (tmp_path / "k" / "router" / "zenoh.json5").read_text()


def test_a_host_of_tasks_is_one_identity_only_when_asked() -> None:
    """``--hosting tasks`` shares one session per process: one ``host`` identity that may
    publish under the team; without it (processes) there is no such credential."""
    assert "own-host" not in {r["id"] for r in access_control(TEAM, "alpha")["rules"]}
    acl = access_control(TEAM, "alpha", host=True)
    own = {r["id"][4:]: r["key_exprs"] for r in acl["rules"] if r["id"].startswith("own-")}
    assert own["host"] == ["fcoord/alpha/**"]
    assert own["d1"] == ["fcoord/alpha/d1/**"]  # the robots' own rules are unchanged
