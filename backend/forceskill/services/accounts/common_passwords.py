"""A short curated list of very common passwords of 12 or more characters, refused as new
passwords (NIST SP 800-63B 3.1.1.2). Shorter ones are refused by the length rule anyway.

Curated by hand from the top of widely published breach-frequency lists; it is not a full
breach corpus (no such list is installed with forceskill's dependencies).
"""

from __future__ import annotations

COMMON_PASSWORDS = frozenset(
    {
        "123456789012",
        "1234567890123",
        "12345678901234",
        "123456789123",
        "123123123123",
        "111111111111",
        "000000000000",
        "121212121212",
        "qwertyuiop12",
        "qwertyuiop123",
        "qwerty123456",
        "qwertyuiopasdf",
        "1q2w3e4r5t6y",
        "1qaz2wsx3edc",
        "zaq12wsxcde3",
        "asdfghjkl123",
        "password1234",
        "password12345",
        "password123456",
        "passwordpassword",
        "p@ssw0rd1234",
        "iloveyou1234",
        "iloveyouiloveyou",
        "abcdefghijkl",
        "abc123abc123",
        "abcd1234abcd",
        "letmein12345",
        "welcome12345",
        "welcome123456",
        "administrator",
        "administrator1",
        "changeme1234",
        "football1234",
        "baseball1234",
        "sunshine1234",
        "princess1234",
        "superman1234",
        "trustno1trustno1",
        "monkey123456",
        "dragon123456",
        "master123456",
        "correcthorsebatterystaple",
        "correct horse battery staple",
    }
)
