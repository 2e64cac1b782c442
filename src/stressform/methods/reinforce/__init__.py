"""Method ``reinforce`` (paper 001): stress-aligned ribs and variable-thickness walls on a
field-aligned quad-dominant cell layout.

Step 1: the weight-optimal strain field with bending (``fields.michell``), its completion into a
cross field (``fields.cross``) and the quad-dominant cell layout (``param``), run alone by
``stressform field``. Step 2 (``pipeline.optimize``, ``stressform run``): the local-global block
optimization on the triangulated cells with its post-processing (``global_local``) and the
inflation into one printable solid (``inflate``).
"""
