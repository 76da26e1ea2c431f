"""The printer link: Marlin serial protocol, projectors, the job log, the print loop and a
virtual Marlin board on a pseudo-terminal."""
