"""cloud summary: counts, bounds, how it was built

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14 19:00:00

"""
from typing import Sequence, Union

from alembic import op
import sqlalchemy as sa

revision: str = '0002'
down_revision: Union[str, Sequence[str], None] = '0001'
branch_labels: Union[str, Sequence[str], None] = None
depends_on: Union[str, Sequence[str], None] = None


def upgrade() -> None:
    with op.batch_alter_table('cloud') as b:
        b.add_column(sa.Column('summary', sa.JSON(), nullable=False, server_default='{}'))


def downgrade() -> None:
    with op.batch_alter_table('cloud') as b:
        b.drop_column('summary')
