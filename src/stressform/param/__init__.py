"""Field-aligned parametrizations and the extraction of their integer iso-lines as cell layouts."""
