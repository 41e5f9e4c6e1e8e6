"""Storage: HDF5 clip files (:mod:`.hdf5`), the SQL catalogue (:mod:`.catalogue`,
:mod:`.models`, :mod:`.motif_rows`) and its migrations (:mod:`.migrate`), the
archive folder (:mod:`.folder`) and its check (:mod:`.check`).

Only this package knows HDF5 and SQL; :mod:`bmsdb.archive` composes it with the
readers, the analysis and the indexes. Import the module you need: this package
imports nothing itself, so opening a catalogue does not load HDF5.
"""
