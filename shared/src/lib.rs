//! trocar shared messages and transports (under construction).
