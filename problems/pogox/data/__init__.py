"""PogoX data: storage (``dataset``), collection (``collect``), interaction signals."""
