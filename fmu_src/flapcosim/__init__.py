"""flapcosim: UVLM aerodynamics and rigid-body structure for strongly coupled free flight."""
