"""Step executor process: the timed trajectory in, step frames out; owns job status."""
