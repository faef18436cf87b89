"""Where a run keeps what it made: a chain's models, tracking data, D_incre and records
(:class:`ChainStore`), each file written atomically and read without running code."""

from tkoop.storage.chain_store import ChainStore

__all__ = ["ChainStore"]
