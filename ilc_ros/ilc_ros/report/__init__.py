"""The run report (``ilc_report``): RMSE tables and figures from a run's bags."""
