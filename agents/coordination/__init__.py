"""fcoord: agents/coordination."""
