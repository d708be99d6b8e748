"""users and roles: accounts with argon2 password hashes, API tokens and login sessions (their
SHA-256 only)

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-16 06:00:00

"""
from typing import Sequence, Union

from alembic import op
import sqlalchemy as sa
from sqlalchemy.schema import SchemaItem

revision: str = '0004'
down_revision: Union[str, Sequence[str], None] = '0003'
branch_labels: Union[str, Sequence[str], None] = None
depends_on: Union[str, Sequence[str], None] = None


def upgrade() -> None:
    op.create_table(
        'app_user',
        sa.Column('id', sa.Integer(), primary_key=True),
        sa.Column('name', sa.String(100), nullable=False, unique=True),
        sa.Column('role', sa.String(20), nullable=False),
        sa.Column('password_hash', sa.Text(), nullable=True),
        sa.Column('disabled', sa.Boolean(), nullable=False, server_default=sa.false()),
        sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    )
    for table in ('api_token', 'login_session'):
        cols: list[SchemaItem] = [
            sa.Column('id', sa.Integer(), primary_key=True),
            sa.Column('user_id', sa.Integer(), sa.ForeignKey('app_user.id', ondelete='CASCADE'), nullable=False),
            sa.Column('digest', sa.String(64), nullable=False, unique=True),
            sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
        ]
        if table == 'api_token':
            cols += [sa.Column('label', sa.String(100), nullable=False, server_default=''),
                     sa.Column('last_used_at', sa.DateTime(timezone=True), nullable=True)]
        else:
            cols += [sa.Column('expires_at', sa.DateTime(timezone=True), nullable=False)]
        op.create_table(table, *cols)
        op.create_index(f'ix_{table}_user_id', table, ['user_id'])


def downgrade() -> None:
    for table in ('login_session', 'api_token'):
        op.drop_index(f'ix_{table}_user_id', table)
        op.drop_table(table)
    op.drop_table('app_user')
