"""The flight log, as PX4's logger module writes it: a ULog per flight (docs/protocol.md)."""
