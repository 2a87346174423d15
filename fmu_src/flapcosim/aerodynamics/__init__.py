"""The unsteady vortex-lattice aerodynamics (the maps G, P, C, L of the spec)."""
