"""Method ``engrave`` (paper 000): holes or kept islands of parametric implicit patterns on a shell."""
