//! fake-scanner: a stand-in for a SICK safety scanner (scenes, replay, CoLa2, faults).

#![forbid(unsafe_code)]
