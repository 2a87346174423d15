"""flapcosim_runner: the co-simulation master (strong and loose coupling), CLI, results."""
