"""Errors of the allocation package (numpy, scipy and OpenCV only, so not tied to the rest of the
toolkit)."""


class AllocationError(ValueError):
    """Input the allocator cannot work with: it says which input and what is wrong."""
