"""Paper 003 (Zhao et al.): stress-constrained thickness optimization of shell objects."""
