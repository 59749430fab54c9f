"""Vehicle-side flight stack: sim-link client, PID cascade, mixer, params, commander."""
