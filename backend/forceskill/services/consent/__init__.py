"""Consent: each subject's consent to video and to research use (`consent.consent_of`)."""
