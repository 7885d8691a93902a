//! SICK safety scanner UDP data output and CoLa2 frames: parse, encode, reassemble. Pure: no sockets, no clock.

#![forbid(unsafe_code)]
