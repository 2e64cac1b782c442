"""Paper 004 (Arora et al.): volumetric Michell trusses, sized on a 3D frame model and built as tubes."""
