"""Controllers: the paper's pole-placement law (eq. 8/12)."""
