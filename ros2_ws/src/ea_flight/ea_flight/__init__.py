"""What a flight is, without flying it: the parameter schema of a whole flight (FlightConfig, composed from every
package's config dataclasses), the presets lookup, and the core recording format (FlightRecord).
"""
