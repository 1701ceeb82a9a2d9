"""Tree builders (teach, redetect), the backend factory and the tick loop."""
