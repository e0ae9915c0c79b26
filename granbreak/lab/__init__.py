"""The single-particle laboratory: Brazilian disc configurations and their closed forms (`disc`),
and the paper's single-particle figures (`figures`, the `granbreak disc` command)."""
from granbreak.lab import disc

__all__ = ["disc"]
