"""The multi-process local deployment: router, world-sim, agents, base station.

Every process is a fresh interpreter (``subprocess``, i.e. fork+exec: no process that
holds a Zenoh session is ever forked — the launcher opens its own session only after it
has started every child).  Each child's stdout and stderr go to ``RUN/logs/<name>.log``;
``RUN/agents.json`` maps each name to pid, tier and role; the manager writes its events
to ``RUN/events.jsonl``.

Stopping is ordered: workers, then managers, then the world, then the router; each gets
SIGTERM (and SIGCONT, in case it was hung with SIGSTOP), then SIGKILL after a grace
period.  Children also watch the launcher's pid and leave by themselves if it vanishes.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from agents.coordination.team import TeamConfig, default_team_path, load_team
from agents.runtime import zenoh_config
from protocol.codec import decode, encode
from protocol.errors import RemoteProtocolError
from protocol.keys import Keys
from protocol.messages import Event, HealthTable, Message

TIER_ORDER = {"daughter": 0, "mother": 1, "grandmother": 2}


class DeployError(RuntimeError):
    """The deployment could not start or was found dead; the message says why."""


@dataclass(frozen=True, slots=True)
class DeployOptions:
    run_dir: Path
    team_path: Path | None = None  # None: the embedded default team
    team_id: str = "default"
    port: int | None = None  # None: a free port on 127.0.0.1
    pulse_period: float = 0.1
    miss_limit: int = 3
    lease_ms: int = 1000
    speed: float = 1.0
    ready_timeout: float = 60.0
    grace: float = 3.0
    scenario: Path | None = None  # a resolved scenario: the world steps, the base hands it over
    hosting: str = "processes"  # or "tasks": every agent an asyncio task of this process
    scan_cache: Path | None = None  # the world keeps built scan tables here

    def __post_init__(self) -> None:
        if self.hosting not in ("processes", "tasks"):
            raise ValueError(f"hosting must be 'processes' or 'tasks', got {self.hosting!r}")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_open(port: int) -> bool:
    """Does something accept TCP connections on 127.0.0.1:``port`` (a router, say)?"""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    with contextlib.suppress(OSError):
        stat = Path(f"/proc/{pid}/stat").read_text()
        if stat.rsplit(")", 1)[1].split()[0] == "Z":
            return False
    return True


@dataclass(slots=True)
class Child:
    """One hosted agent: a process, or (``--hosting tasks``) an asyncio task here."""

    name: str
    tier: str
    role: str
    proc: subprocess.Popen[bytes] | None = None
    task: asyncio.Task[None] | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid if self.proc is not None else os.getpid()

    def poll(self) -> int | None:
        """The exit code once it has ended, else ``None``."""
        if self.proc is not None:
            return self.proc.poll()
        assert self.task is not None
        if not self.task.done():
            return None
        if self.task.cancelled():
            return -9
        return 1 if self.task.exception() is not None else 0


@dataclass(slots=True)
class Deployment:
    """A running local deployment.  Use ``async with Deployment(options) as d: …``."""

    options: DeployOptions
    team: TeamConfig = field(init=False)
    keys: Keys = field(init=False)
    endpoint: str = ""
    children: dict[str, Child] = field(default_factory=dict)
    session: Any = None
    events: list[Event] = field(default_factory=list)
    on_event: Callable[[Event], None] | None = None
    _subs: list[Any] = field(default_factory=list)
    _loop: asyncio.AbstractEventLoop | None = None
    _router: Any = None
    _log_handler: logging.FileHandler | None = None
    _live: set[str] = field(default_factory=set)
    _event_waiters: list[tuple[Callable[[Event], bool], asyncio.Future[Event]]] = field(
        default_factory=list
    )

    def __post_init__(self) -> None:
        self.keys = Keys(self.options.team_id)

    @property
    def run_dir(self) -> Path:
        return self.options.run_dir

    # --- start -------------------------------------------------------------------------
    async def start(self) -> None:
        opts = self.options
        run = opts.run_dir
        (run / "logs").mkdir(parents=True, exist_ok=True)
        src = opts.team_path or default_team_path()
        self.team = load_team(src)  # validate before starting anything
        team_file = run / "team.toml"
        if Path(src).resolve() != team_file.resolve():  # noqa: ASYNC240
            shutil.copyfile(src, team_file)
        events = run / "events.jsonl"
        events.unlink(missing_ok=True)
        port = opts.port or free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self._loop = asyncio.get_running_loop()

        if opts.hosting == "tasks":
            await self._start_router_here()
        else:
            self._spawn(
                "router",
                "router",
                "router",
                [sys.executable, "-m", "deploy.router", "--listen", self.endpoint],
            )
        deadline = time.monotonic() + 10
        while not port_open(port):
            if self.children["router"].poll() is not None or time.monotonic() > deadline:
                raise DeployError(
                    f"router did not start on {self.endpoint}: see {self._log('router')}"
                )
            await asyncio.sleep(0.05)

        scenario = ["--scenario", str(opts.scenario)] if opts.scenario else []
        world_extra = [*scenario, "--out", str(run)] if opts.scenario else []
        if opts.scan_cache is not None:
            world_extra += ["--scan-cache", str(opts.scan_cache)]
        plan: list[tuple[str, str, str, list[str]]] = [
            ("world", "world", "world", ["--speed", str(opts.speed), *world_extra])
        ]
        robots = sorted(self.team.robots, key=lambda r: (-TIER_ORDER[r.tier], r.name))
        for r in robots:
            extra = ["--events", str(events)] if r.tier == "grandmother" else []
            role = "grandmother" if r.tier == "grandmother" else "worker"
            plan.append((r.name, r.tier, role, extra))
        plan.append(("base", "base", "base", scenario))
        for name, tier, role, extra in plan:
            if opts.hosting == "tasks":
                self._start_task(name, tier, role, team_file, extra)
            else:
                self._spawn(
                    name, tier, role, self._agent_cmd(name, self._common(team_file) + extra)
                )
        self.write_agents_json()

        # Only now, with every child started, open our own session.
        self.session = await asyncio.to_thread(
            zenoh.open, zenoh_config("client", connect=(self.endpoint,))
        )
        self._subs.append(
            self.session.declare_subscriber(
                self.keys.events, zenoh.handlers.Callback(self._on_event_sample, indirect=False)
            )
        )
        self._subs.append(
            self.session.liveliness().declare_subscriber(
                self.keys.all_alive,
                zenoh.handlers.Callback(self._on_token_sample, indirect=False),
                history=True,
            )
        )
        await self.wait_ready()

    def _common(self, team_file: Path) -> list[str]:
        opts = self.options
        return [
            "--team",
            str(team_file),
            "--team-id",
            opts.team_id,
            "--connect",
            self.endpoint,
            "--pulse-period",
            str(opts.pulse_period),
            "--miss-limit",
            str(opts.miss_limit),
            "--lease-ms",
            str(opts.lease_ms),
            "--exit-with-parent",
            str(os.getpid()),
        ]

    # --- hosting tasks -------------------------------------------------------------------------
    async def _start_router_here(self) -> None:
        router = await asyncio.to_thread(
            zenoh.open, zenoh_config("router", listen=(self.endpoint,))
        )
        self._router = router
        # Agents hosted here log to one file, as processes would to theirs.
        handler = logging.FileHandler(self._log("agents"), encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        fl = logging.getLogger("fcoord")
        fl.addHandler(handler)
        fl.setLevel(logging.INFO)
        fl.propagate = False
        self._log_handler = handler
        self.children["router"] = Child(
            "router", "router", "router", task=asyncio.create_task(_forever(), name="router")
        )

    def _start_task(
        self, name: str, tier: str, role: str, team_file: Path, extra: list[str]
    ) -> None:
        """Run one agent as a task here, through the same argument parser as a process."""
        from agents.main import build
        from agents.runtime import serve
        from deploy.cli import build_parser
        from deploy.cmd_runtime import agent_options

        # --brain-inline: the agents here share one GIL (see Stepper.in_thread).
        args = build_parser().parse_args(
            ["agent", "--robot", name, *self._common(team_file)[:-2], *extra, "--brain-inline"]
        )
        options = agent_options(args)
        config, agent_role = build(options)
        task = asyncio.create_task(serve(config, agent_role, handle_signals=False), name=name)
        task.add_done_callback(_log_task_end)
        self.children[name] = Child(name, tier, role, task=task)

    def _agent_cmd(self, name: str, args: list[str]) -> list[str]:
        return [sys.executable, "-m", "agents", "--robot", name, *args]

    def _log(self, name: str) -> Path:
        return self.run_dir / "logs" / f"{name}.log"

    def _spawn(self, name: str, tier: str, role: str, cmd: list[str]) -> None:
        log = self._log(name).open("wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(
            cmd,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            close_fds=True,
        )
        log.close()
        self.children[name] = Child(name, tier, role, proc)

    def write_agents_json(self) -> None:
        doc = {
            "team_id": self.options.team_id,
            "router": self.endpoint,
            "launcher_pid": os.getpid(),
            "team_file": str(self.run_dir / "team.toml"),
            "agents": {
                c.name: {"pid": c.pid, "tier": c.tier, "role": c.role}
                for c in self.children.values()
            },
        }
        tmp = self.run_dir / "agents.json.tmp"
        tmp.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        tmp.replace(self.run_dir / "agents.json")

    async def wait_ready(self) -> None:
        """Every agent's token is up, the base station handed over and left."""
        expected = {r.name for r in self.team.robots} | {"world"}
        deadline = time.monotonic() + self.options.ready_timeout
        missing = expected
        while True:
            present = self._tokens()
            missing = expected - present
            base = self.children["base"].poll()
            if not missing and base == 0:
                return
            for name, child in self.children.items():
                code = child.poll()
                if code is not None and not (name == "base" and code == 0):
                    raise DeployError(
                        f"{name} exited with code {code} during start: see {self._log(name)}"
                    )
            if time.monotonic() > deadline:
                what = f"no token from {', '.join(sorted(missing))}" if missing else "no handover"
                raise DeployError(f"not ready after {self.options.ready_timeout} s: {what}")
            await asyncio.sleep(0.05)

    def _tokens(self) -> set[str]:
        return set(self._live)

    def _on_token_sample(self, sample: zenoh.Sample) -> None:
        name = self.keys.sender_of(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            self._live.add(name)  # set operations are atomic under the GIL
        else:
            self._live.discard(name)

    # --- events --------------------------------------------------------------------------
    def _on_event_sample(self, sample: zenoh.Sample) -> None:
        loop = self._loop
        if loop is None:
            return
        payload = sample.payload.to_bytes()
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(self._deliver_event, payload)

    def _deliver_event(self, payload: bytes) -> None:
        try:
            ev = decode(payload, team=self.options.team_id, key=self.keys.events)
        except RemoteProtocolError:
            return
        if not isinstance(ev, Event):
            return
        self.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)
        for pred, fut in list(self._event_waiters):
            if not fut.done() and pred(ev):
                fut.set_result(ev)

    def watch(self, key: str, handler: Callable[[Message], None]) -> None:
        """Call ``handler`` on the event loop for every valid message on ``key``."""
        loop = asyncio.get_running_loop()
        team = self.options.team_id

        def deliver(payload: bytes, k: str) -> None:
            try:
                msg = decode(payload, team=team, key=k)
            except RemoteProtocolError:
                return
            handler(msg)

        def on_sample(sample: zenoh.Sample) -> None:
            data, k = sample.payload.to_bytes(), str(sample.key_expr)
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(deliver, data, k)

        self._subs.append(
            self.session.declare_subscriber(key, zenoh.handlers.Callback(on_sample, indirect=False))
        )

    def publish(self, key: str, message: Message) -> None:
        self.session.put(key, encode(message, self.options.team_id))

    async def wait_event(self, pred: Callable[[Event], bool], within: float) -> Event:
        """The first event (already seen or coming) that satisfies ``pred``."""
        for ev in self.events:
            if pred(ev):
                return ev
        fut: asyncio.Future[Event] = asyncio.get_running_loop().create_future()
        entry = (pred, fut)
        self._event_waiters.append(entry)
        try:
            async with asyncio.timeout(within):
                return await fut
        finally:
            self._event_waiters.remove(entry)

    async def health(self, within: float = 2.0) -> HealthTable:
        return await asyncio.to_thread(
            query_health, self.session, self.keys, self.options.team_id, within
        )

    # --- failure injection ----------------------------------------------------------------
    def signal(self, name: str, sig: int) -> None:
        """Send ``sig`` to an agent; with ``--hosting tasks`` only SIGKILL (task abort)."""
        child = self.children.get(name)
        if child is None:
            raise DeployError(f"no agent {name!r} in this deployment")
        if child.task is not None:
            if sig != signal.SIGKILL:
                raise DeployError(f"{signal.Signals(sig).name} needs --hosting processes")
            child.task.cancel()  # the agent's session goes with it, the token is withdrawn
            return
        os.kill(child.pid, sig)

    # --- stop ------------------------------------------------------------------------------
    async def stop(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subs.clear()
        if self.session is not None:
            session, self.session = self.session, None
            with contextlib.suppress(Exception):
                session.close()
        # The manager first, so that it records no "failures" of robots we are stopping.
        groups = [
            [c for c in self.children.values() if c.tier == "grandmother" or c.name == "base"],
            [c for c in self.children.values() if c.tier in ("mother", "daughter")],
            [c for c in self.children.values() if c.name == "world"],
            [c for c in self.children.values() if c.name == "router"],
        ]
        for group in groups:
            await self._stop_group(group)

    async def _stop_group(self, group: list[Child]) -> None:
        live = [c for c in group if c.poll() is None]
        for c in live:
            if c.task is not None:
                c.task.cancel()
            elif c.proc is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(c.pid, signal.SIGTERM)
                    os.kill(c.pid, signal.SIGCONT)
        tasks = [c.task for c in live if c.task is not None]
        if tasks:
            await asyncio.wait(tasks, timeout=self.options.grace)
        deadline = time.monotonic() + self.options.grace
        while any(c.poll() is None for c in live) and time.monotonic() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(0.05)
        for c in live:
            if c.proc is not None and c.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    c.proc.kill()
                await asyncio.to_thread(c.proc.wait)
        if any(c.name == "router" for c in group) and self._log_handler is not None:
            fl = logging.getLogger("fcoord")
            fl.removeHandler(self._log_handler)
            fl.propagate = True
            self._log_handler.close()
            self._log_handler = None
        if any(c.name == "router" for c in group) and self._router is not None:
            router, self._router = self._router, None
            with contextlib.suppress(Exception):
                router.close()

    async def __aenter__(self) -> Deployment:
        try:
            await self.start()
        except BaseException:
            await self.stop()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()


def query_health(session: Any, keys: Keys, team_id: str, timeout: float) -> HealthTable:
    """Ask the manager for its health table (``manager/status``)."""
    for reply in session.get(keys.status, timeout=timeout):
        if reply.ok is None:
            continue
        msg = decode(reply.ok.payload.to_bytes(), team=team_id, key=keys.status)
        if isinstance(msg, HealthTable):
            return msg
    raise DeployError(f"the manager did not answer on {keys.status} within {timeout} s")


def load_run(run_dir: Path) -> dict[str, Any]:
    """Read ``RUN/agents.json`` of a live deployment, or raise :class:`DeployError`."""
    path = run_dir / "agents.json"
    if not path.is_file():
        raise DeployError(f"{run_dir} is not a run directory (no agents.json)")
    try:
        doc: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise DeployError(f"{path}: unreadable: {exc}") from exc
    if not pid_alive(int(doc.get("launcher_pid", -1))):
        raise DeployError(
            f"the deployment in {run_dir} is not running (launcher pid "
            f"{doc.get('launcher_pid')} is gone)"
        )
    return doc


def _log_task_end(task: asyncio.Task[None]) -> None:
    """A task-hosted agent that dies of an exception says so, as a process would."""
    if not task.cancelled() and task.exception() is not None:
        logging.getLogger("fcoord.launcher").error(
            "agent %s died", task.get_name(), exc_info=task.exception()
        )


async def _forever() -> None:
    await asyncio.Event().wait()
