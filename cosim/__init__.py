"""Co-simulation master, batch runner, report and the ``varload`` command line."""
