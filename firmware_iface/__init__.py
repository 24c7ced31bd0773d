"""The NUC <-> microcontroller serial protocol of robotd (see PROTOCOL.md beside this file).

- :mod:`firmware_iface.messages` — message types, fields, units (the wire format as data)
- :mod:`firmware_iface.codec` — COBS + CRC-16 framing, strict and streaming decoders
- :mod:`firmware_iface.link` — :class:`~firmware_iface.link.McuLink`, the asyncio link
- :mod:`firmware_iface.sim_mcu` — :class:`~firmware_iface.sim_mcu.SimulatedMcu` on a pty
- ``firmware/`` — the reference ATmega2560 firmware in C, its host test and simavr harness

This package depends only on :mod:`robotd.errors` (the shared exception tree), cobs and
pyserial(-asyncio-fast): the hardware-facing side depends on nothing above it.
"""
