"""Partitions: one dynamic partition per survey, keyed `<field>/<date>` like its folder."""

import dagster as dg

surveys = dg.DynamicPartitionsDefinition(name="surveys")


def partition_key(field: str, date: str) -> str:
    return f"{field}/{date}"
