"""The specializing compiler and its shading IR (docs/architecture.md sections 3.2-3.3).

This package is the leaf of the dependency graph: it imports nothing else of
Lightspeed, so the IR, its numpy interpreter and the static/dynamic
split can be used and tested on their own.
"""
