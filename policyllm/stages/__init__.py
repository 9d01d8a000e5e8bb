"""Pipeline stages: decision (is the car doing what was asked?), tuner, and the loop.

Import the stages from their modules (``policyllm.stages.tuner``, ``.pipeline``, ``.audit``,
``.decision``); the main names are also exported by ``policyllm``.
"""
