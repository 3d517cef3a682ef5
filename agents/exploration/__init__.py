"""fcoord: agents/exploration."""
