"""Sans-IO robot brains: the manager's, the planner's and the explorer's decisions.

A brain takes one :class:`~protocol.brain.StepInput` per superstep (sim time, the
mails delivered to it in (sender, seq) order, its body's observation, health facts) and
returns a :class:`~protocol.brain.StepOutput` (mails, commands for its body, when to
wake).  It imports nothing from zenoh or asyncio and never reads a clock, so the same
brain runs in a process, in a task, or in a unit test.
"""
