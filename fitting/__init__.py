"""Fitting analytic BRDFs to reflectance data: solvers, metrics, tables and the CLI."""

__all__: list[str] = []
