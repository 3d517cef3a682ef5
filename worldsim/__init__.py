"""fcoord: worldsim."""
