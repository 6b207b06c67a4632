"""Thin Prefect tasks: each wraps one ragrasp library call for caching, retries and fan-out."""
