"""Deploy: behaviour bundles, the pure-Python phone runtime, the IOIO wire protocol,
the phone-host bridge and the hardware-in-the-loop simulator (the deploy issue).

Depends on :mod:`agents` and :mod:`behaviours` only.
"""
