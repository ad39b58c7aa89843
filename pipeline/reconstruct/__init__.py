"""``r2r2r reconstruct``: scan photos or video -> metric, table-aligned part assets."""
