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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import zenoh

from agents.coordination.team import TeamConfig, default_team_path, load_team
from deploy.agent import AgentOptions, build
from deploy.forking import Forked, start_server
from deploy.netns import Hosts
from deploy.operator import Operator
from deploy.router import RX_THREADS, router_config
from deploy.secrets import HOST, OPERATOR, Secrets, credentials, load_signing, make_secrets
from protocol.keys import Keys
from protocol.messages import Event, HealthTable, Message
from protocol.runtime.session import serve, zenoh_config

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
    drop_mail: float = 0.0  # test hook: every robot loses this share of its mail at sending
    seed: int = 0  # seeds the drop draw
    # Hosts as network namespaces (deploy.netns): robot → host name; unplaced robots, the
    # world and the base station run on host "a" (here).  Each host gets its own router.
    hosts: Hosts | None = None
    placement: tuple[tuple[str, str], ...] = ()
    # Per-run credentials and router access control (deploy.secrets).  Hosts in network
    # namespaces run without (their routers would need credentials of their own).
    secure: bool = True
    # Robot processes on this host are forked from a server that has imported the agents
    # (deploy.forking): a dozen of them started in 8–11 s of set-up, importing at once on
    # two cores.  False: each starts as `python -m deploy.agent`.
    fork: bool = True

    def __post_init__(self) -> None:
        if self.hosting not in ("processes", "tasks"):
            raise ValueError(f"hosting must be 'processes' or 'tasks', got {self.hosting!r}")
        if self.placement and self.hosts is None:
            raise ValueError("placement needs hosts (deploy.netns.Hosts)")
        if self.hosts is not None and self.hosting != "processes":
            raise ValueError("hosts in network namespaces need hosting='processes'")
        for robot, host in self.placement:
            if self.hosts is not None and host not in self.hosts.names:
                raise ValueError(f"placement: {robot} on unknown host {host!r} "
                                 f"(hosts: {', '.join(self.hosts.names)})")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_open(port: int) -> bool:
    """Does something accept TCP connections on 127.0.0.1:``port`` (a router, say)?"""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def process_state(pid: int) -> str | None:
    """The state letter of ``/proc/<pid>/stat`` (``R``, ``S``, ``T`` stopped, ``Z`` zombie,
    …), or None if it cannot be read (gone, or no /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
        return stat.rsplit(")", 1)[1].split()[0]  # (comm may hold spaces and parentheses)
    except (OSError, IndexError):
        return None


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return process_state(pid) != "Z"


@dataclass(slots=True)
class Child:
    """One hosted agent: a process, or (``--hosting tasks``) an asyncio task here."""

    name: str
    tier: str
    role: str
    proc: subprocess.Popen[bytes] | Forked | None = None
    task: asyncio.Task[None] | None = None
    cmd: tuple[str, ...] = ()  # how it was started (a supervised child is started again so)
    restarts: int = 0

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


#: What a deployment writes into its run directory by robot, kept from nothing before it:
#: robots append to their history (a robot restarted mid-run goes on in its own file) and
#: the manager to the event log, so a run into a reused directory was checked against the
#: earlier run's history too (cells only that run acknowledged counted as lost) and kept
#: its robots' acknowledged cells beside this one's.
#: ``final.json`` says which manager (and epoch) wrote ``global_map.npy`` and ``acked/``:
#: an earlier run's newer epoch would keep this run's manager from writing its own.
RUN_OWN = ("history", "acked", "events.jsonl", "final.json", "global_map.npy")


def fresh_run_dir(run: Path) -> None:
    """Make ``run`` ready for a deployment: the previous run's :data:`RUN_OWN` removed
    (everything else a run writes it overwrites)."""
    for name in RUN_OWN:
        stale = run / name
        if stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale)
        else:
            stale.unlink(missing_ok=True)


@dataclass(slots=True)
class Deployment:
    """A running local deployment.  Use ``async with Deployment(options) as d: …``."""

    options: DeployOptions
    team: TeamConfig = field(init=False)
    keys: Keys = field(init=False)
    endpoint: str = ""
    children: dict[str, Child] = field(default_factory=dict)
    link: Operator | None = None  # our own session, opened once every child is started
    _on_event: Callable[[Event], None] | None = None
    _router: Any = None
    _host_session: Any = None  # the session of the agents hosted here as tasks
    _log_handler: logging.FileHandler | None = None
    _supervisor: asyncio.Task[None] | None = None
    secrets: Secrets | None = None

    def __post_init__(self) -> None:
        self.keys = Keys(self.options.team_id)

    @property
    def run_dir(self) -> Path:
        return self.options.run_dir

    @property
    def operator(self) -> Operator:
        if self.link is None:
            raise DeployError("the deployment is not started")
        return self.link

    @property
    def managers(self) -> tuple[str, ...]:
        """The robots that may manage: the first, then those that may stand by."""
        from agents.coordination.team import managing_robots

        return managing_robots(self.team)

    @property
    def live(self) -> set[str]:
        """The agents whose liveliness token is present."""
        return self._tokens()

    @property
    def manager(self) -> str:
        """The active manager as the events say (the handover's, then each takeover's)."""
        return self.link.manager if self.link is not None else ""

    @property
    def term(self) -> int:
        """The active manager's epoch, as the events say."""
        return self.link.term if self.link is not None else 0

    @property
    def events(self) -> list[Event]:
        """Every manager event seen so far."""
        return self.link.events if self.link is not None else []

    @property
    def on_event(self) -> Callable[[Event], None] | None:
        return self._on_event

    @on_event.setter
    def on_event(self, handler: Callable[[Event], None] | None) -> None:
        self._on_event = handler
        if self.link is not None:
            self.link.on_event = handler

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
        fresh_run_dir(run)
        events = run / "events.jsonl"
        port = opts.port or free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        if opts.secure and opts.hosts is None:
            self.secrets = make_secrets(self.team, opts.team_id, run / "secrets", self.endpoint,
                                        host=opts.hosting == "tasks")

        if opts.hosting == "tasks":
            await self._start_router_here()
        else:
            if opts.fork:
                start_server()  # it imports the agents while the router comes up
            cmd = [sys.executable, "-m", "deploy.router", "--listen", self.endpoint,
                   "--exit-with-parent", str(os.getpid())]  # fmt: skip
            if self.secrets is not None:
                cmd += ["--config", str(self.secrets.router)]
            if opts.hosts is not None:  # reachable from every other host, links leased
                for h in opts.hosts.hosts.values():
                    if h.netns is not None:
                        cmd += ["--listen", f"tcp/{h.address}:{port}"]
                # a thread for each link that may go silent at once, and two to spare
                # (deploy.router.receiving_threads: each blocks one as it is closed)
                rx = max(RX_THREADS, len(opts.hosts.hosts) + 2)
                cmd += ["--lease-ms", str(opts.lease_ms), "--rx-threads", str(rx)]
            self._spawn("router", "router", "router", cmd)
        deadline = time.monotonic() + 10
        while not port_open(port):
            if self.children["router"].poll() is not None or time.monotonic() > deadline:
                raise DeployError(
                    f"router did not start on {self.endpoint}: see {self._log('router')}"
                )
            await asyncio.sleep(0.05)
        endpoints = {"a": self.endpoint}
        if opts.hosts is not None:
            endpoints.update(await self._start_host_routers(opts.hosts, port))
        where = dict(opts.placement)

        common = AgentOptions(
            robot="",
            team=team_file,
            team_id=opts.team_id,
            connect=(self.endpoint,),
            pulse_period=opts.pulse_period,
            miss_limit=opts.miss_limit,
            lease_ms=opts.lease_ms,
            exit_with_parent=os.getpid(),
            seed=opts.seed,
            rejections=run / "history",
        )

        def creds(name: str) -> tuple[tuple[str, str], ...]:
            return credentials(self.secrets.client(name))[1] if self.secrets else ()

        robot = replace(common, history=run / "history", drop_mail=opts.drop_mail)
        plan: list[tuple[str, str, AgentOptions]] = [
            (
                "world",
                "world",
                replace(
                    common,
                    robot="world",
                    speed=opts.speed,
                    scenario=opts.scenario,
                    out_dir=run if opts.scenario else None,
                    scan_cache=opts.scan_cache,
                ),
            )
        ]
        robots = sorted(self.team.robots, key=lambda r: (-TIER_ORDER[r.tier], r.name))
        for r in robots:
            manager = r.tier == "grandmother"
            plan.append(
                (
                    "grandmother" if manager else "worker",
                    r.tier,
                    replace(robot, robot=r.name, events=events if manager else None),
                )
            )
        base = ("base", "base", replace(common, robot="base", scenario=opts.scenario))
        if opts.hosting == "tasks":
            await self._open_host_session(creds(HOST))

        def start(role: str, tier: str, agent: AgentOptions) -> None:
            if opts.hosting == "tasks":
                self._start_task(tier, role, replace(
                    agent, zenoh_cfg=creds(agent.robot),
                    credentials=self.secrets.client(agent.robot) if self.secrets else None))
            else:
                if self.secrets is not None:
                    agent = replace(agent, credentials=self.secrets.client(agent.robot))
                host = where.get(agent.robot, "a")
                agent = replace(agent, connect=(endpoints[host],))
                prefix = opts.hosts[host].prefix() if opts.hosts is not None else []
                self._spawn(agent.robot, tier, role, [*prefix, *agent_command(agent)])

        for role, tier, agent in plan:
            start(role, tier, agent)
        # Only now, with the world and the robots started, open our own session — and
        # before the base station, whose handover makes the first manager say so: an event
        # published before our subscriber existed was never seen, and a run whose driver
        # did not know the manager waited in vain for it to report its own death (seen
        # once in a suite run with robots as tasks, which start within milliseconds).
        self.link = Operator(self.endpoint, opts.team_id, creds(OPERATOR),
                             load_signing(self.secrets.client(OPERATOR), OPERATOR)
                             if self.secrets else None)  # fmt: skip
        self.link.on_event = self._on_event
        await self.link.open()
        start(*base)
        self.write_agents_json()
        await self.wait_ready()

    async def _start_host_routers(self, hosts: Hosts, port_a: int) -> dict[str, str]:
        """One router per other host, in its namespace, linked to host a's router."""
        out: dict[str, str] = {}
        for h in hosts.hosts.values():
            if h.netns is None:
                continue
            port = free_port()  # any port is free in a namespace of our own
            out[h.name] = f"tcp/127.0.0.1:{port}"
            name = f"router-{h.name}"
            self._spawn(name, "router", "router", [
                *h.prefix(), sys.executable, "-m", "deploy.router", "--listen", out[h.name],
                "--connect", f"tcp/{h.address}:{port_a}",
                "--lease-ms", str(self.options.lease_ms)])  # fmt: skip
            probe = [*h.prefix(), "bash", "-c", f"exec 3<>/dev/tcp/127.0.0.1/{port}"]
            deadline = time.monotonic() + 10
            while (await asyncio.to_thread(subprocess.run, probe, capture_output=True,
                                           check=False)).returncode != 0:
                if self.children[name].poll() is not None or time.monotonic() > deadline:
                    raise DeployError(f"router of host {h.name} did not start on "
                                      f"{out[h.name]}: see {self._log(name)}")  # fmt: skip
                await asyncio.sleep(0.05)
        return out

    # --- hosting tasks -------------------------------------------------------------------------
    async def _start_router_here(self) -> None:
        conf = zenoh_config("router", listen=(self.endpoint,))
        if self.secrets is not None:
            conf = router_config(self.secrets.router, (self.endpoint,))
        router = await asyncio.to_thread(zenoh.open, conf)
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

    async def _open_host_session(self, auth: tuple[tuple[str, str], ...]) -> None:
        """The one session every agent hosted here shares (see ``Runtime.shared``): with a
        session each, 500 agents made 500 links to the router in this one process, and
        during start-up their liveliness tokens vanished by the hundred (leases lapsing
        while the process was busy; this was seen together with the n² publisher
        declarations, so which of the two starved them was not told apart)."""
        conf = zenoh_config("client", connect=(self.endpoint,), lease_ms=self.options.lease_ms,
                            extra=auth)  # fmt: skip
        self._host_session = await asyncio.to_thread(zenoh.open, conf)

    def _start_task(self, tier: str, role: str, agent: AgentOptions) -> None:
        """Run one agent as a task here, composed by the same :func:`deploy.agent.build`."""
        # The agents here share one GIL: brains step inline (see Stepper.in_thread); they
        # end with this process, so they watch no parent.
        config, agent_role = build(replace(agent, brain_thread=False, exit_with_parent=None))
        name = agent.robot
        task = asyncio.create_task(
            serve(config, agent_role, handle_signals=False, session=self._host_session), name=name)
        task.add_done_callback(_log_task_end)
        self.children[name] = Child(name, tier, role, task=task)

    def _log(self, name: str) -> Path:
        return self.run_dir / "logs" / f"{name}.log"

    def _spawn(self, name: str, tier: str, role: str, cmd: list[str]) -> None:
        proc: subprocess.Popen[bytes] | Forked
        if self.options.fork and cmd[:3] == [sys.executable, "-m", "deploy.agent"]:
            proc = Forked("deploy.agent:main", cmd[3:], self._log(name))
        else:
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
        old = self.children.get(name)
        self.children[name] = Child(name, tier, role, proc, cmd=tuple(cmd),
                                    restarts=old.restarts if old is not None else 0)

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
        return set(self.link.live) if self.link is not None else set()

    def watch(self, key: str, handler: Callable[[Message], None]) -> None:
        """Call ``handler`` on the event loop for every valid message on ``key``."""
        self.operator.watch(key, handler)

    def publish(self, key: str, message: Message) -> None:
        self.operator.publish(key, message)

    async def wait_event(
        self, pred: Callable[[Event], bool], within: float, since: int = 0
    ) -> Event:
        """The first event (already seen from ``events[since]`` on, or coming) that
        satisfies ``pred``."""
        return await self.operator.wait_event(pred, within, since)

    async def health(self, within: float = 2.0) -> HealthTable:
        return await self.operator.health(within)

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
        if self.link is not None:
            link, self.link = self.link, None
            with contextlib.suppress(Exception):
                await link.close()
        # The manager first, so that it records no "failures" of robots we are stopping.
        groups = [
            [c for c in self.children.values() if c.tier == "grandmother" or c.name == "base"],
            [c for c in self.children.values() if c.tier in ("mother", "daughter")],
            [c for c in self.children.values() if c.name == "world"],
            [c for c in self.children.values() if c.tier == "router" and c.name != "router"],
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
        if any(c.name == "router" for c in group):
            self._close_here()

    def _close_here(self) -> None:
        """What hosting tasks opened in this process: the agents' log, their shared
        session and the router."""
        if self._log_handler is not None:
            fl = logging.getLogger("fcoord")
            fl.removeHandler(self._log_handler)
            fl.propagate = True
            self._log_handler.close()
            self._log_handler = None
        for attr in ("_host_session", "_router"):
            session = getattr(self, attr)
            setattr(self, attr, None)
            if session is not None:
                with contextlib.suppress(Exception):
                    session.close()

    # --- supervision (an OTP-style one-for-one supervisor of the infrastructure) ------------
    def _supervised(self) -> list[str]:
        """The router(s) always; the world only when it holds no run (a clock world)."""
        names = [c.name for c in self.children.values() if c.tier == "router"]
        if self.options.scenario is None and "world" in self.children:
            names.append("world")
        return names

    async def supervise(self, period: float = 0.1, max_restarts: int = 5) -> None:
        """Restart a router (on the same endpoint: agents reconnect by themselves, Zenoh
        retries every 0.1–0.5 s) or a clock world that died, saying so on the console and
        in ``events.jsonl``; a world that holds a run cannot be restarted (its state is the
        run): the driver ends the run naming it."""
        if self.options.hosting != "processes":
            return
        while True:
            await asyncio.sleep(period)
            for name in self._supervised():
                child = self.children[name]
                code = child.poll()
                if code is None or not child.cmd:
                    continue
                if child.restarts >= max_restarts:
                    continue
                child.restarts += 1
                t0 = time.monotonic()
                self._spawn(name, child.tier, child.role, list(child.cmd))
                self.write_agents_json()
                what = f"{name} exited ({code}); restarted (pid {self.children[name].pid}, " \
                       f"restart {self.children[name].restarts} of {max_restarts})"  # fmt: skip
                print(f"supervisor: {what}", flush=True)
                self._launcher_event(f"{name}_restarted", name, what,
                                     round((time.monotonic() - t0) * 1000, 1))

    def _launcher_event(self, event: str, robot: str, detail: str, ms: float) -> None:
        line = {"sender": "launcher", "event": event, "robot": robot, "cause": "supervisor",
                "wall_time": time.time(), "sim_time": -1.0, "detail": detail,
                "term": 0, "spawn_ms": ms}  # fmt: skip
        with contextlib.suppress(OSError), (self.run_dir / "events.jsonl").open(
                "a", encoding="utf-8") as f:  # fmt: skip
            f.write(json.dumps(line) + "\n")

    async def __aenter__(self) -> Deployment:
        try:
            await self.start()
        except BaseException:
            await self.stop()
            raise
        self._supervisor = asyncio.create_task(self.supervise(), name="supervisor")
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._supervisor is not None:
            self._supervisor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._supervisor
        await self.stop()


def agent_command(agent: AgentOptions) -> list[str]:
    """The command line that starts ``agent`` as its own process (``python -m deploy.agent``)."""
    cmd = [sys.executable, "-m", "deploy.agent", "--robot", agent.robot, "--team", str(agent.team),
           "--team-id", agent.team_id, "--pulse-period", str(agent.pulse_period),
           "--miss-limit", str(agent.miss_limit), "--lease-ms", str(agent.lease_ms)]  # fmt: skip
    for endpoint in agent.connect:
        cmd += ["--connect", endpoint]
    if agent.exit_with_parent is not None:
        cmd += ["--exit-with-parent", str(agent.exit_with_parent)]
    if agent.robot == "world":
        cmd += ["--speed", str(agent.speed)]
    if agent.drop_mail:
        cmd += ["--drop-mail", repr(agent.drop_mail), "--seed", str(agent.seed)]
    for flag, value in (("--events", agent.events), ("--scenario", agent.scenario),
                        ("--out", agent.out_dir), ("--scan-cache", agent.scan_cache),
                        ("--history", agent.history),
                        ("--rejections", agent.rejections),
                        ("--zenoh-config", agent.credentials)):  # fmt: skip
        if value is not None:
            cmd += [flag, str(value)]
    return cmd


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
    creds = Secrets(run_dir / "secrets").client(OPERATOR)
    try:
        doc["auth"] = credentials(creds)[1] if creds.is_file() else ()
        doc["signing"] = load_signing(creds, OPERATOR) if creds.is_file() else None
    except ValueError as exc:
        raise DeployError(str(exc)) from None
    return doc


def _log_task_end(task: asyncio.Task[None]) -> None:
    """A task-hosted agent that dies of an exception says so, as a process would."""
    if not task.cancelled() and task.exception() is not None:
        logging.getLogger("fcoord.launcher").error(
            "agent %s died", task.get_name(), exc_info=task.exception()
        )


async def _forever() -> None:
    await asyncio.Event().wait()
