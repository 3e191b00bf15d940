"""The robot link: CBOR messages over a stream socket (see docs/robot-link.md)."""
