"""Task files: their schema, the runner that executes them through a robot link, and the run report."""
