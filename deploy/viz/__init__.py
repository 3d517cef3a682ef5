"""Seeing a run with the field's tools: Foxglove live, MCAP recordings, replays as video."""
