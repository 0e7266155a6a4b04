"""Runnable studies as data plus thin code: the paper's experiment."""
