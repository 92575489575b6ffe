"""The control and status socket: protocol, server and client."""
