"""The G-code language (pure): program text in, canonical blocks out — the lexer, the
interpreter's modal state and parameters, arcs, and the program summary."""
