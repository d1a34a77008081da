"""Layer 0 of ``envs``: pieces with no project imports (file I/O, the chain's node and hop
indexing, polyhedral norms)."""
