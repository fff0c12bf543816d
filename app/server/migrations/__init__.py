"""Alembic migrations of the server's database (applied at start-up by ``app.server.migrate``)."""
