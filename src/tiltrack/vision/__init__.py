"""Vision in the loop: rendered camera images and real detectors (needs the `vision` extra)."""
