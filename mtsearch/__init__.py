"""mtsearch: reproduction of Wang & Fang's multi-agent massive-target cooperative search."""

from mtsearch.config import EnvConfig

__all__ = ["EnvConfig"]
__version__ = "0.1.0"
