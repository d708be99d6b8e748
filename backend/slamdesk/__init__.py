"""slamdesk: an interactive web mapping editor for mobile-mapping surveys."""

__version__ = "0.1.0"
