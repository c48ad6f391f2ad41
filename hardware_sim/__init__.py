"""The simulated machine: the coprocessor's step buffer, the plant and the encoders.

It knows the frame format from ``protocol`` alone, as a real coprocessor would.
"""
