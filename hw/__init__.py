"""Deploy: the pure-Python phone runtime (:mod:`hw.runtime`, :mod:`hw.phone`), the IOIO
wire protocol and links (:mod:`hw.ioio`, :mod:`hw.transport`), telemetry
(:mod:`hw.telemetry`), the phone-host bridge (:mod:`hw.bridge`), the
hardware-in-the-loop simulator (:mod:`hw.hil`), identification and re-tuning
(:mod:`hw.identify`) and their commands (:mod:`hw.cli`). See docs/deploy.md.

Depends on :mod:`agents` and :mod:`behaviours` only; the phone-side modules import
neither numpy nor casadi nor OpenCV.
"""
