"""The benchmark: metrics, protocols, the controller interface, reports and
the server. Submissions follow :mod:`schemas.submission`."""
