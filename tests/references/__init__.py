"""Readable reference implementations the tests compare the inlined kernels with."""
