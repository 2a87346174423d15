"""The MuJoCo rigid body (the map S of the spec)."""
