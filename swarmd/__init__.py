"""swarmd: formation control for swarms of gas-sensing robots (Marjovi & Marques) over Zenoh."""

__version__ = "0.1.0"
