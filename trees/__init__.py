"""Tree builders (teach, redetect) and the tick loop. Above them: the application (app/)."""
