"""fcoord: worldsim — the world simulator.

Pure core (no zenoh/asyncio/msgpack, no wall clock; time and seeds come from the caller):

* :mod:`worldsim.world` — ``World`` (grids, cell size, explorable area, start) and the
  coordinate convention (row 0 at the top, y-down metres from the top-left corner).
* :mod:`worldsim.generate` — ``generate_world(...)``: the paper's random worlds.
* :mod:`worldsim.files` / :mod:`worldsim.formats` — ``load_world``/``save_world``; MovingAI
  ``.map``, ROS map_server PGM + YAML (+ fcoord's bog layer), PNG.
* :mod:`worldsim.robots` — ``RobotSpec``, ``Pose``, commands (``FollowPath``, ``SetVelocity``,
  ``Stop``, ``Scan``), ``Event``, ``ScanResult``/``ScanBatch``, ``Coverage``.
* :mod:`worldsim.sim` — ``Sim``: bodies, collisions, commands, faults and the sim clock
  (``step``/``advance``/``advance_until``).
* :mod:`worldsim.motion` — timed waypoint plans and the checks on motion commands.
* :mod:`worldsim.scanning` — line scans, one class per scan model (``GridScanner``,
  ``ExactScanner``), and ground-truth coverage.
* :mod:`worldsim.scantable` — the default (grid) scan model: per-world first-hit tables,
  equal to the exact caster from the cell centre at the quantised heading.
* :mod:`worldsim.raycast`, :mod:`worldsim.geometry` — exact vectorised ray casting and disc
  clearance.
* :mod:`worldsim.pacing` — ``Pacer`` (sim time vs an injected wall clock).
* :mod:`worldsim.conformance` — ``check_api``/``check_seed`` for any world implementation.

:mod:`worldsim.bench` times the core (``fcoord bench world``); :mod:`worldsim.server` is the
world's process shell (the superstep barrier over Zenoh), built by ``deploy.agent``.
"""
