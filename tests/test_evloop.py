"""fcoord run and the agents' processes run on uvloop's event loop (deploy.evloop)."""

from __future__ import annotations

import asyncio

from deploy import evloop


def test_long_running_processes_run_on_uvloop() -> None:
    async def which() -> str:
        await asyncio.sleep(0)
        return type(asyncio.get_running_loop()).__module__

    assert evloop.run(which()).startswith("uvloop")
