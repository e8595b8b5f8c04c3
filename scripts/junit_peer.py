#!/usr/bin/env python3
"""Reads a JUnit XML file with junitparser (a reader no one here wrote) and prints what it
sees as JSON: per suite its counts, and each test case's class, name and result.

    python3 scripts/junit_peer.py FILE
"""
import json
import sys

from junitparser import Error, Failure, JUnitXml, Skipped


def main(path):
    xml = JUnitXml.fromfile(path)
    suites = []
    for suite in xml:
        cases = []
        for case in suite:
            result = "passed"
            message = None
            for r in case.result:
                if isinstance(r, Failure):
                    result, message = "failure", r.message
                elif isinstance(r, Error):
                    result, message = "error", r.message
                elif isinstance(r, Skipped):
                    result, message = "skipped", r.message
            cases.append(
                {"classname": case.classname, "name": case.name, "result": result, "message": message}
            )
        suites.append(
            {
                "name": suite.name,
                "tests": suite.tests,
                "failures": suite.failures,
                "skipped": suite.skipped,
                "errors": suite.errors,
                "cases": cases,
            }
        )
    print(json.dumps({"tests": xml.tests, "failures": xml.failures, "suites": suites}))


if __name__ == "__main__":
    main(sys.argv[1])
