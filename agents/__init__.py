"""fcoord: agents."""
