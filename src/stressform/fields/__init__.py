"""Fields on surfaces and volumes: optimal strain fields (Michell continua), cross fields, alternatives."""
