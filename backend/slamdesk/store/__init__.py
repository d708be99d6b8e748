"""The project store: SQLAlchemy models, migrations, and the functions that read/write them."""

from ..npz import pack_array, unpack_array
from .db import Store

__all__ = ["Store", "pack_array", "unpack_array"]
