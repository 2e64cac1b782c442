"""Method ``reinforce`` (paper 001): stress-aligned ribs and variable-thickness walls on a
field-aligned quad-dominant cell layout.

Part 1 (this version): the weight-optimal strain field with bending (``fields.michell``), its
completion into a cross field (``fields.cross``) and the quad-dominant cell layout
(``param``), run by ``stressform field``. Part 2 (cell optimization, inflation) is not here yet.
"""
