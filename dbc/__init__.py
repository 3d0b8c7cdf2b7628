"""The DBC files shipped with dls-can, importable as ``dls_can.dbc`` (see ``signals.dbc_files``)."""
