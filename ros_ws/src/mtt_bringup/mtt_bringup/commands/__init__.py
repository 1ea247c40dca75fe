"""The user's commands: each module's ``main(argv)`` is a console script and a ``scripts/*.py``."""
