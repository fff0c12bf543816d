"""exorehab application layer: the command line, and the server wiring plant and control."""
