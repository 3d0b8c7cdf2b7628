"""The DBC files shipped with dls-can, importable as ``dls_can.dbc`` (see ``dls_can.signals.dbc_files``)."""
