"""robotd: the on-robot localization daemon of a wheeled soccer robot.

See README.md for the two set-up commands and ../DESIGN for the architecture.
"""

__version__ = "0.1.0"
