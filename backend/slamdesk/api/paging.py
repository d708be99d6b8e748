"""Pages of the list endpoints: ?limit= and ?offset= in, the rows of that page out, with the
number of rows in all (X-Total-Count) and the next page's address (Link: <...>; rel="next",
RFC 8288) in the headers. The body stays a plain list; the dashboard follows the headers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, TypeVar
from urllib.parse import urlencode

from fastapi import Query, Request, Response
from sqlalchemy import Select
from sqlalchemy.orm import Session

from ..store import repo

DEFAULT_LIMIT = 500
MAX_LIMIT = 5000
T = TypeVar("T")


@dataclass(frozen=True)
class Page:
    limit: int
    offset: int
    request: Request
    response: Response

    def send(self, rows: list[T], total: int) -> list[T]:
        self.response.headers["X-Total-Count"] = str(total)
        if self.offset + len(rows) < total:
            query = {**self.request.query_params, "offset": str(self.offset + len(rows)), "limit": str(self.limit)}
            self.response.headers["Link"] = f'<{self.request.url.path}?{urlencode(query)}>; rel="next"'
        return rows

    def of_query(self, s: Session, q: Select) -> list:
        """The page of a query's rows, counted and cut by the database."""
        rows, total = repo.paged(s, q, self.limit, self.offset)
        return self.send(rows, total)

    def of_list(self, items: Sequence[T]) -> list[T]:
        """The page of rows made in full first (derived per recording: spans, weak stretches)."""
        return self.send(list(items[self.offset:self.offset + self.limit]), len(items))


def page(request: Request, response: Response,
         limit: int = Query(DEFAULT_LIMIT, ge=1, le=MAX_LIMIT, description="at most this many rows; the "
                            "X-Total-Count header says how many there are, the Link header where the next page is"),
         offset: int = Query(0, ge=0, description="rows skipped (in the list's order)")) -> Page:
    return Page(limit, offset, request, response)
