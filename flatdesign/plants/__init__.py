"""The plants: each one a symbolic description plus its numeric data (parameters, limits, charts)."""
