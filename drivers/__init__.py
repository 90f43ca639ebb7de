"""Hardware and transport drivers (MAVLink, Zenoh, sensors) behind the interfaces onboard declares."""
