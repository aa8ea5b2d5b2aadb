"""Benchmarks (`make bench`): each module measures one area and writes <out>/<name>.json."""
