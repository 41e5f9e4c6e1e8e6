"""Readers and writers at the edge: motion files in, the neutral skeleton and
motion out (no database). :mod:`.formats` is the table of formats."""
from .asf import AsfSkeleton, parse_asf, read_asf
from .amc import parse_amc, read_amc, write_amc, format_amc
from .formats import FORMATS, find_asf, format_for, read_source
from .metadata import read_metadata_sheet

__all__ = ["AsfSkeleton", "parse_asf", "read_asf", "parse_amc", "read_amc", "write_amc",
           "format_amc", "read_metadata_sheet", "FORMATS", "find_asf", "format_for",
           "read_source"]
