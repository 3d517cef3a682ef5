"""fcoord: deploy."""
