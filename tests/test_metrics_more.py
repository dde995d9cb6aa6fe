"""Tests added for the mutation run (docs/mutation.md)."""
