"""Foundations every other package builds on: the SMPL-family body model
(:mod:`core.body`), rotations and rigid transforms (numpy and torch),
atomic file writes, hashing and provenance, the stage protocol, documented
config fields, and the project's error types (:mod:`core.errors`)."""
