"""One module per paper figure: run(...) -> data, and the metrics of the data."""
