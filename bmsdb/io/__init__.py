"""Readers and writers of Acclaim ASF/AMC files and metadata sheets (no database)."""
from .asf import parse_asf, read_asf
from .amc import Motion, parse_amc, read_amc, write_amc, format_amc
from .metadata import read_metadata_sheet

__all__ = ["parse_asf", "read_asf", "Motion", "parse_amc", "read_amc", "write_amc",
           "format_amc", "read_metadata_sheet"]
