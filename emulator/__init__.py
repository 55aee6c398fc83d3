"""The plant side: actuator models, position sensor, engine, fault injection."""
