"""formation_ros: decentralised formation control around a target (El Kamel et al., 2009)."""

__version__ = "0.1.0"
