"""Coverage-guided fuzzing (atheris) of every parser that reads bytes from outside robotd.

Nothing here imports robotd at package import time: :mod:`tests.fuzz.harness` must import
the parsers inside ``atheris.instrument_imports()`` so that their branches are traced.
"""
