"""fcoord: protocol."""
