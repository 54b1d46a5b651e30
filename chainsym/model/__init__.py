"""The model of a scenario: the immutable spec records every later stage reads."""
