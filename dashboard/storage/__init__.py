"""Storage: one SQLAlchemy engine (SQLite in the data dir by default), transactions, migrations."""

from .database import Database
from .migrations import Migration, migrate

__all__ = ["Database", "Migration", "migrate"]
