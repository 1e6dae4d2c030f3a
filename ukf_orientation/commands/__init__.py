"""Sub-commands of the ``ukf-orientation`` command line (each: ``add_parser``, ``run``)."""
