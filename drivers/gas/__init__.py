"""MOS gas sensors behind a microcontroller ADC bridge: line protocol, conversions, detection."""
