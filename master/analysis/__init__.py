"""Analysis of results: thickness tables and metrics, measured vs simulated, pictures."""
