"""The compute of farmmap: one package per stage (see docs/design.md)."""

# See pipeline/__init__.py: zlib must be loaded before pycolmap.
import zlib  # noqa: F401
