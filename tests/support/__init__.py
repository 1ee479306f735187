"""Helpers for the tests (not test modules): the service as a subprocess or in-process, record
files, profiles, the decision core on an in-memory history."""
