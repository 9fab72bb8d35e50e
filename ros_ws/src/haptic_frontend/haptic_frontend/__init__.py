"""The dental-simulator front end: a Foxglove WebSocket bridge and a browser view."""
