"""The supervisor: starts a run's nodes without launch files, watches, records and reports it."""
