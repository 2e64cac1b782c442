"""Implementations of the published methods stressform reproduces, one subpackage per paper."""
