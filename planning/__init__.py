"""Planning (pure): canonical blocks in, the timed trajectory out — one exact profile per
motion block (``planner``), the blends that join them (``blend`` and its look-ahead,
superposition and polynomial kinds), the executed path's check, and the offline plan
stream the commands use."""
