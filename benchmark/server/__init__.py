"""The benchmark server: accounts, phases and quotas, submissions, the scoring queue,
the leaderboard and downloads (FastAPI + SQLAlchemy 2, SQLite or PostgreSQL).

Import :func:`benchmark.server.app.create_app` for the API and
:class:`benchmark.server.worker.Worker` for a scoring worker; the heavy
dependencies (``pip install forcekit[server]``) are imported only there.
"""
